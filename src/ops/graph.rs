//! `opros graph APP.xml [--format dot|mermaid|svg] [-o FILE]`: draws a checked application (or
//! composite): its nodes and composites as clusters, its components with their ports, and its
//! connections, coloured by port kind (data blue, event orange, service green).
//!
//! The profile is loaded and validated exactly as `opros check` does ([`crate::validate`]). A
//! profile with errors of its own is not drawn (its diagnostics are the error); one that only
//! this host binary cannot run (a component or payload type it does not register) is drawn,
//! and the reasons are printed as a warning. DOT and Mermaid
//! are text for other tools to lay out. SVG is laid out and drawn here, so that `graph` needs
//! nothing installed: a layered layout (each component in the column after the latest
//! component that sends to it; back edges of a cycle are ignored for the columns) inside nested
//! bands, one per node and, within it, one per composite, so that clusters never overlap. It is
//! written by hand because the layout crates available either shell out to graphviz or bring a
//! layout engine far larger than these few boxes need.
//!
//! In the SVG every component is a `<g class="component" data-name="...">` and every
//! connection a `<path class="connection" data-source="C.P" data-target="C.P" data-kind="...">`,
//! so that a program can read the drawing back.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use profiles::plan::Plan;
use rt_executor::port::{PortDirection, PortKind};
use rt_executor::registry::Registry;

use crate::validate;

/// Options of `opros graph`.
#[derive(Debug, clap::Args)]
pub struct GraphArgs {
    /// An application or composite profile.
    pub file: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Dot)]
    pub format: Format,
    /// Write to FILE instead of standard output.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Directories of components searched for bare references (as `opros check --components`).
    #[arg(long = "components", value_name = "DIR")]
    pub components: Vec<PathBuf>,
}

/// What `opros graph` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Graphviz DOT.
    Dot,
    /// A Mermaid flowchart.
    Mermaid,
    /// SVG, laid out by opros.
    Svg,
}

/// Drawing failed.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// The profile does not check (every diagnostic, one a line).
    #[error("{0}")]
    Invalid(String),
    /// The profile is not an application or composite.
    #[error("{path} is a {kind} profile: `opros graph` draws applications and composites")]
    NotAnApplication {
        /// The file.
        path: String,
        /// Its kind.
        kind: String,
    },
    /// The output cannot be written.
    #[error("cannot write {path}")]
    Write {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Runs `opros graph`.
pub fn run(args: GraphArgs, registry: &Registry) -> Result<bool, GraphError> {
    let plan = checked_plan(&args.file, &args.components, registry)?;
    let text = render(&plan, args.format);
    match &args.output {
        Some(p) => std::fs::write(p, text).map_err(|source| GraphError::Write {
            path: p.display().to_string(),
            source,
        })?,
        None => print!("{text}"),
    }
    Ok(true)
}

/// Loads and validates `file` as `opros check` does; its plan.
pub fn checked_plan(
    file: &std::path::Path,
    components: &[PathBuf],
    registry: &Registry,
) -> Result<Plan, GraphError> {
    let options = validate::load_options(components);
    let request = validate::Request {
        file,
        options: &options,
        registry,
        host: None,
    };
    let outcome = match validate::validate(request) {
        Ok(v) => v.outcome,
        Err(e) => {
            // The profile may be sound and only this host binary unable to run it (a payload
            // type or component nobody registered here): it is still drawn, with the reasons.
            let outcome = profiles::check_file_with(file, &options)
                .map_err(|e| GraphError::Invalid(e.to_string()))?;
            if outcome.plan.is_some() {
                eprintln!("opros graph: drawn as profiled; this binary could not run it:\n{e}");
            }
            outcome
        }
    };
    outcome.plan.ok_or_else(|| GraphError::NotAnApplication {
        path: file.display().to_string(),
        kind: format!("{:?}", outcome.kind).to_lowercase(),
    })
}

/// The drawing of `plan` in `format`.
pub fn render(plan: &Plan, format: Format) -> String {
    let g = Model::of(plan);
    match format {
        Format::Dot => g.dot(),
        Format::Mermaid => g.mermaid(),
        Format::Svg => g.svg(),
    }
}

/// The colour of a port kind.
fn colour(kind: PortKind) -> &'static str {
    match kind {
        PortKind::Data => "#1f77b4",
        PortKind::Event => "#ff7f0e",
        PortKind::Service => "#2ca02c",
    }
}

fn kind_name(kind: PortKind) -> &'static str {
    match kind {
        PortKind::Data => "data",
        PortKind::Event => "event",
        PortKind::Service => "service",
    }
}

/// Whether a port is drawn on the left (receives, or provides a service).
fn on_left(d: PortDirection) -> bool {
    matches!(d, PortDirection::Input | PortDirection::Provided)
}

struct Port {
    name: String,
    kind: PortKind,
    direction: PortDirection,
    type_name: String,
}

struct Comp {
    name: String,
    /// The last part of the hierarchical name.
    label: String,
    implementation: String,
    ports: Vec<Port>,
}

struct Edge {
    kind: PortKind,
    from: (usize, usize),
    to: (usize, usize),
    route: String,
}

/// A cluster: a node or a composite, with its components and sub-clusters.
#[derive(Default)]
struct Group {
    label: String,
    composite: bool,
    comps: Vec<usize>,
    children: BTreeMap<String, Group>,
    order: Vec<String>,
}

impl Group {
    fn child(&mut self, key: &str, label: &str) -> &mut Group {
        if !self.children.contains_key(key) {
            self.order.push(key.to_string());
        }
        self.children
            .entry(key.to_string())
            .or_insert_with(|| Group {
                label: label.to_string(),
                composite: true,
                ..Group::default()
            })
    }

    fn ordered(&self) -> impl Iterator<Item = &Group> {
        self.order.iter().filter_map(|k| self.children.get(k))
    }
}

struct Model {
    name: String,
    comps: Vec<Comp>,
    edges: Vec<Edge>,
    /// One group per node.
    root: Group,
}

impl Model {
    fn of(plan: &Plan) -> Model {
        let composites: Vec<&str> = plan.composites.iter().map(|c| c.name.as_str()).collect();
        let mut comps = Vec::new();
        let mut index = BTreeMap::new();
        let mut root = Group::default();
        for n in &plan.nodes {
            root.child(n.id(), &format!("node {}", n.id())).composite = false;
        }
        for c in &plan.components {
            let i = comps.len();
            index.insert(c.name.clone(), i);
            let ports = c
                .ports
                .iter()
                .map(|p| Port {
                    name: p.name.clone(),
                    kind: p.kind,
                    direction: p.direction,
                    type_name: p
                        .data_type
                        .as_ref()
                        .map(|t| t.canonical.clone())
                        .or_else(|| p.service_type.clone())
                        .unwrap_or_default(),
                })
                .collect();
            // The composites that contain it, outermost first.
            let mut path: Vec<&str> = composites
                .iter()
                .copied()
                .filter(|k| c.name.starts_with(&format!("{k}.")))
                .collect();
            path.sort_by_key(|k| k.len());
            let mut g = root.child(&c.node, &format!("node {}", c.node));
            g.composite = false;
            for k in &path {
                let label = k.rsplit('.').next().unwrap_or(k);
                g = g.child(k, label);
            }
            g.comps.push(i);
            let label = match path.last() {
                Some(k) => c.name[k.len() + 1..].to_string(),
                None => c.name.clone(),
            };
            comps.push(Comp {
                name: c.name.clone(),
                label,
                implementation: c.implementation.clone(),
                ports,
            });
        }
        let port_of = |comps: &[Comp], c: usize, p: &str| -> Option<usize> {
            comps[c].ports.iter().position(|x| x.name == p)
        };
        let mut edges = Vec::new();
        for k in &plan.connections {
            let (Some(&a), Some(&b)) = (
                index.get(&k.source.component),
                index.get(&k.target.component),
            ) else {
                continue;
            };
            let (Some(pa), Some(pb)) = (
                port_of(&comps, a, &k.source.port),
                port_of(&comps, b, &k.target.port),
            ) else {
                continue;
            };
            edges.push(Edge {
                kind: k.kind,
                from: (a, pa),
                to: (b, pb),
                route: k.route.to_string(),
            });
        }
        Model {
            name: plan.name.clone(),
            comps,
            edges,
            root,
        }
    }

    fn port_label(p: &Port) -> String {
        if p.type_name.is_empty() {
            p.name.clone()
        } else {
            format!("{} : {}", p.name, p.type_name)
        }
    }

    // ---- DOT ----

    fn dot(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "digraph {} {{", dq(&self.name));
        s.push_str("  rankdir=LR;\n  compound=true;\n  fontname=\"Helvetica\";\n");
        s.push_str("  node [shape=plaintext, fontname=\"Helvetica\"];\n");
        s.push_str("  edge [fontname=\"Helvetica\", fontsize=10];\n");
        let mut n = 0;
        for g in self.root.ordered() {
            self.dot_group(&mut s, g, 1, &mut n);
        }
        for e in &self.edges {
            let (a, pa) = e.from;
            let (b, pb) = e.to;
            let _ = writeln!(
                s,
                "  {}:p{pa}:e -> {}:p{pb}:w [color={}, label={}];",
                dq(&self.comps[a].name),
                dq(&self.comps[b].name),
                dq(colour(e.kind)),
                dq(&format!("{} ({})", kind_name(e.kind), e.route)),
            );
        }
        s.push_str("}\n");
        s
    }

    fn dot_group(&self, s: &mut String, g: &Group, depth: usize, n: &mut usize) {
        let pad = "  ".repeat(depth);
        *n += 1;
        let _ = writeln!(s, "{pad}subgraph cluster_{n} {{");
        let _ = writeln!(s, "{pad}  label={};", dq(&g.label));
        let style = if g.composite { "dashed" } else { "rounded" };
        let _ = writeln!(s, "{pad}  style={style};");
        for &c in &g.comps {
            let c = &self.comps[c];
            let mut t = String::from(
                "<table border=\"1\" cellborder=\"0\" cellspacing=\"0\" cellpadding=\"3\">",
            );
            let _ = write!(
                t,
                "<tr><td><b>{}</b></td></tr><tr><td><font point-size=\"9\">{}</font></td></tr>",
                xml(&c.label),
                xml(&c.implementation)
            );
            for (i, p) in c.ports.iter().enumerate() {
                let align = if on_left(p.direction) {
                    "left"
                } else {
                    "right"
                };
                let _ = write!(
                    t,
                    "<tr><td port=\"p{i}\" align=\"{align}\"><font color=\"{}\">{}</font></td></tr>",
                    colour(p.kind),
                    xml(&Self::port_label(p))
                );
            }
            t.push_str("</table>");
            let _ = writeln!(s, "{pad}  {} [label=<{t}>];", dq(&c.name));
        }
        for child in g.ordered() {
            self.dot_group(s, child, depth + 1, n);
        }
        let _ = writeln!(s, "{pad}}}");
    }

    // ---- Mermaid ----

    fn mermaid(&self) -> String {
        let mut s = String::from("flowchart LR\n");
        let mut n = 0;
        for g in self.root.ordered() {
            self.mermaid_group(&mut s, g, 1, &mut n);
        }
        for e in &self.edges {
            let _ = writeln!(
                s,
                "  c{}p{} -->|{}| c{}p{}",
                e.from.0,
                e.from.1,
                kind_name(e.kind),
                e.to.0,
                e.to.1
            );
        }
        for (i, e) in self.edges.iter().enumerate() {
            let _ = writeln!(s, "  linkStyle {i} stroke:{}", colour(e.kind));
        }
        for k in [PortKind::Data, PortKind::Event, PortKind::Service] {
            let _ = writeln!(
                s,
                "  classDef {} stroke:{},color:{}",
                kind_name(k),
                colour(k),
                colour(k)
            );
        }
        s
    }

    fn mermaid_group(&self, s: &mut String, g: &Group, depth: usize, n: &mut usize) {
        let pad = "  ".repeat(depth);
        *n += 1;
        let _ = writeln!(s, "{pad}subgraph g{n}[\"{}\"]", mq(&g.label));
        for &ci in &g.comps {
            let c = &self.comps[ci];
            let _ = writeln!(
                s,
                "{pad}  subgraph c{ci}[\"{} ({})\"]",
                mq(&c.label),
                mq(&c.implementation)
            );
            for (pi, p) in c.ports.iter().enumerate() {
                let _ = writeln!(
                    s,
                    "{pad}    c{ci}p{pi}[\"{}\"]:::{}",
                    mq(&Self::port_label(p)),
                    kind_name(p.kind)
                );
            }
            let _ = writeln!(s, "{pad}  end");
        }
        for child in g.ordered() {
            self.mermaid_group(s, child, depth + 1, n);
        }
        let _ = writeln!(s, "{pad}end");
    }

    // ---- SVG ----

    /// The column of every component: longest path from a component nothing sends to.
    fn columns(&self) -> Vec<usize> {
        let n = self.comps.len();
        let mut col = vec![0usize; n];
        // Bellman-Ford style relaxation, at most n rounds: a cycle stops growing there.
        for _ in 0..n {
            let mut changed = false;
            for e in &self.edges {
                let (a, b) = (e.from.0, e.to.0);
                if a != b && col[b] < col[a] + 1 && col[a] + 1 < n {
                    col[b] = col[a] + 1;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        col
    }

    fn svg(&self) -> String {
        let col = self.columns();
        let columns = col.iter().copied().max().map_or(1, |m| m + 1);
        let mut boxes = vec![Rect::default(); self.comps.len()];
        let mut clusters = Vec::new();
        let mut y = MARGIN;
        for g in self.root.ordered() {
            y = self.layout_group(g, 0, y, columns, &col, &mut boxes, &mut clusters) + GAP;
        }
        let width = MARGIN * 2.0 + columns as f64 * (BOX_W + COL_GAP) - COL_GAP + 2.0 * PAD;
        let height = y + MARGIN;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" \
             width=\"{width:.0}\" height=\"{height:.0}\" viewBox=\"0 0 {width:.0} {height:.0}\" \
             font-family=\"Helvetica, Arial, sans-serif\" font-size=\"11\">"
        );
        let _ = writeln!(s, "<title>{}</title>", xml(&self.name));
        let _ = writeln!(
            s,
            "<rect x=\"0\" y=\"0\" width=\"{width:.0}\" height=\"{height:.0}\" fill=\"white\"/>"
        );
        for (r, label, composite, depth) in &clusters {
            let dash = if *composite {
                " stroke-dasharray=\"5,3\""
            } else {
                ""
            };
            let fill = if *composite { "#fafafa" } else { "#f0f0f0" };
            let _ = writeln!(
                s,
                "<g class=\"cluster\" data-kind=\"{}\" data-depth=\"{depth}\"><rect x=\"{:.1}\" \
                 y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" rx=\"6\" fill=\"{fill}\" \
                 stroke=\"#888\"{dash}/><text x=\"{:.1}\" y=\"{:.1}\" font-weight=\"bold\">{}</text></g>",
                if *composite { "composite" } else { "node" },
                r.x,
                r.y,
                r.w,
                r.h,
                r.x + 6.0,
                r.y + 14.0,
                xml(label)
            );
        }
        for (i, c) in self.comps.iter().enumerate() {
            let r = boxes[i];
            let _ = writeln!(
                s,
                "<g class=\"component\" data-name=\"{}\"><rect x=\"{:.1}\" y=\"{:.1}\" \
                 width=\"{:.1}\" height=\"{:.1}\" rx=\"3\" fill=\"white\" stroke=\"#333\"/>\
                 <text x=\"{:.1}\" y=\"{:.1}\" font-weight=\"bold\" text-anchor=\"middle\">{}</text>\
                 <text x=\"{:.1}\" y=\"{:.1}\" font-size=\"9\" fill=\"#666\" text-anchor=\"middle\">{}</text>",
                xml(&c.name),
                r.x,
                r.y,
                r.w,
                r.h,
                r.x + r.w / 2.0,
                r.y + 14.0,
                xml(&c.label),
                r.x + r.w / 2.0,
                r.y + 26.0,
                xml(&c.implementation)
            );
            for (pi, p) in c.ports.iter().enumerate() {
                let (px, py) = port_anchor(&r, pi, p.direction);
                let (tx, anchor) = if on_left(p.direction) {
                    (px + 8.0, "start")
                } else {
                    (px - 8.0, "end")
                };
                let _ = writeln!(
                    s,
                    "<g class=\"port\" data-name=\"{}\" data-kind=\"{}\"><circle cx=\"{px:.1}\" \
                     cy=\"{py:.1}\" r=\"4\" fill=\"{}\"/><text x=\"{tx:.1}\" y=\"{:.1}\" \
                     text-anchor=\"{anchor}\" fill=\"{}\">{}</text></g>",
                    xml(&p.name),
                    kind_name(p.kind),
                    colour(p.kind),
                    py + 4.0,
                    colour(p.kind),
                    xml(&Self::port_label(p))
                );
            }
            s.push_str("</g>\n");
        }
        for e in &self.edges {
            let (a, pa) = e.from;
            let (b, pb) = e.to;
            let ca = &self.comps[a];
            let cb = &self.comps[b];
            let (x1, y1) = port_anchor(&boxes[a], pa, ca.ports[pa].direction);
            let (x2, y2) = port_anchor(&boxes[b], pb, cb.ports[pb].direction);
            let dx = ((x2 - x1).abs() / 2.0).max(40.0);
            // Leave from the side the port is drawn on, arrive on the other's side.
            let c1 = if on_left(ca.ports[pa].direction) {
                x1 - dx
            } else {
                x1 + dx
            };
            let c2 = if on_left(cb.ports[pb].direction) {
                x2 - dx
            } else {
                x2 + dx
            };
            let _ = writeln!(
                s,
                "<path class=\"connection\" data-source=\"{}.{}\" data-target=\"{}.{}\" \
                 data-kind=\"{}\" data-route=\"{}\" d=\"M {x1:.1} {y1:.1} C {c1:.1} {y1:.1}, \
                 {c2:.1} {y2:.1}, {x2:.1} {y2:.1}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.6\"/>",
                xml(&ca.name),
                xml(&ca.ports[pa].name),
                xml(&cb.name),
                xml(&cb.ports[pb].name),
                kind_name(e.kind),
                xml(&e.route),
                colour(e.kind)
            );
        }
        let mut ly = height - 10.0;
        for k in [PortKind::Service, PortKind::Event, PortKind::Data] {
            let _ = writeln!(
                s,
                "<g class=\"legend\"><line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" \
                 stroke=\"{}\" stroke-width=\"2\"/><text x=\"{:.1}\" y=\"{:.1}\">{}</text></g>",
                MARGIN,
                ly - 4.0,
                MARGIN + 20.0,
                ly - 4.0,
                colour(k),
                MARGIN + 24.0,
                ly,
                kind_name(k)
            );
            ly -= 14.0;
        }
        s.push_str("</svg>\n");
        s
    }

    /// Lays out `g` from `y`: its own components in their columns, then its sub-clusters below
    /// them; the y after it.
    #[allow(clippy::too_many_arguments)]
    fn layout_group(
        &self,
        g: &Group,
        depth: usize,
        top: f64,
        columns: usize,
        col: &[usize],
        boxes: &mut [Rect],
        clusters: &mut Vec<(Rect, String, bool, usize)>,
    ) -> f64 {
        let inset = PAD * depth as f64;
        let mut y_of = vec![top + HEADER; columns];
        for &c in &g.comps {
            let k = col[c];
            let h = box_height(&self.comps[c]);
            boxes[c] = Rect {
                x: MARGIN + PAD + k as f64 * (BOX_W + COL_GAP),
                y: y_of[k],
                w: BOX_W,
                h,
            };
            y_of[k] += h + ROW_GAP;
        }
        let mut y = y_of.iter().copied().fold(top + HEADER, f64::max);
        for child in g.ordered() {
            y = self.layout_group(child, depth + 1, y, columns, col, boxes, clusters) + ROW_GAP;
        }
        let bottom = y;
        let width = columns as f64 * (BOX_W + COL_GAP) - COL_GAP + 2.0 * PAD - 2.0 * inset;
        clusters.push((
            Rect {
                x: MARGIN + inset,
                y: top,
                w: width.max(BOX_W),
                h: bottom - top,
            },
            g.label.clone(),
            g.composite,
            depth,
        ));
        // Outer clusters are drawn first: sort by depth when emitting.
        clusters.sort_by_key(|c| c.3);
        bottom
    }
}

const MARGIN: f64 = 16.0;
const PAD: f64 = 12.0;
const HEADER: f64 = 22.0;
const GAP: f64 = 16.0;
const ROW_GAP: f64 = 12.0;
const COL_GAP: f64 = 90.0;
const BOX_W: f64 = 230.0;
const PORT_ROW: f64 = 16.0;
const BOX_TOP: f64 = 34.0;

#[derive(Debug, Clone, Copy, Default)]
struct Rect {
    x: f64,
    y: f64,
    w: f64,
    h: f64,
}

fn box_height(c: &Comp) -> f64 {
    BOX_TOP + c.ports.len() as f64 * PORT_ROW + 6.0
}

/// Where port `i` sits on its component's box.
fn port_anchor(r: &Rect, i: usize, d: PortDirection) -> (f64, f64) {
    let y = r.y + BOX_TOP + i as f64 * PORT_ROW + PORT_ROW / 2.0;
    if on_left(d) { (r.x, y) } else { (r.x + r.w, y) }
}

/// A DOT double-quoted string.
fn dq(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// Text for a Mermaid quoted label.
fn mq(s: &str) -> String {
    s.replace('"', "#quot;")
}

/// Text for XML (SVG, and DOT's HTML labels).
fn xml(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}
