//! Haar cascades in OpenCV's XML format (the "new" format written by `opencv_traincascade`,
//! `<cascade type_id="opencv-cascade-classifier">`), loaded into flat arrays.
//!
//! What is read, as OpenCV 4's `CascadeClassifierImpl::Data::read` reads it: `stageType` (only
//! `BOOST`), `featureType` (only `HAAR`), `width`/`height`, `featureParams/maxCatCount` (only 0:
//! ordered features), every stage's `stageThreshold` (stored minus `1e-5f`, as OpenCV does) and
//! weak classifiers (`internalNodes` as `left right featureIdx threshold` quadruples,
//! `leafValues`), and the global `features` list (`rects` of `x y w h weight`, at most three).
//! Numbers are parsed as `f64` and narrowed to `f32`, like OpenCV's `(float)` of a `FileNode`.
//!
//! Refused with an error naming file:line:column: LBP and HOG cascades, categorical features,
//! tilted (45°) Haar features, the old `opencv-haar-classifier` format, and anything that would
//! make evaluation index outside the window or the cascade's arrays (a rectangle outside the
//! window, a feature index past the list, a tree whose child does not come after its parent).

use std::path::{Path, PathBuf};

use super::xml::{self, Element};

/// OpenCV subtracts this from every stage threshold when it loads a cascade.
const THRESHOLD_EPS: f32 = 1e-5;

/// Largest window side accepted (OpenCV's cascades use 18–24 px; this only bounds memory).
const MAX_WINDOW: u32 = 1024;

/// A cascade that cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum CascadeError {
    /// The file cannot be read.
    #[error("{}: cannot read the cascade: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is not well-formed XML, or not a valid cascade.
    #[error("{}:{line}:{column}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column (characters).
        column: usize,
        /// What is wrong, naming the element.
        message: String,
    },
    /// A valid cascade of a kind this detector does not evaluate.
    #[error("{}:{line}:{column}: unsupported cascade: {message}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column (characters).
        column: usize,
        /// What is not supported.
        message: String,
    },
}

impl CascadeError {
    /// Line and column of the error in the file, if it has a position.
    pub fn position(&self) -> Option<(usize, usize)> {
        match self {
            CascadeError::Read { .. } => None,
            CascadeError::Invalid { line, column, .. }
            | CascadeError::Unsupported { line, column, .. } => Some((*line, *column)),
        }
    }
}

/// One rectangle of a Haar feature, in window coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct HaarRect {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
    pub weight: f32,
}

/// A Haar feature: the weighted sum of two or three rectangle sums.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Feature {
    /// Unused rectangles are zero-sized with weight 0.
    pub rects: [HaarRect; 3],
}

/// An internal node of a weak tree: go left if `feature value < threshold`. A child index
/// `> 0` names the next node of the same tree, `<= 0` the leaf `-index`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Node {
    pub feature: u32,
    pub threshold: f32,
    pub left: i32,
    pub right: i32,
}

/// A weak classifier: a tree of `node_count` nodes from `first_node`, and `node_count + 1`
/// leaves from `first_leaf`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Weak {
    pub first_node: u32,
    pub node_count: u32,
    pub first_leaf: u32,
}

/// A stage: weak classifiers `first..first + count`; the window passes if the sum of their
/// votes is not below `threshold`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Stage {
    pub first: u32,
    pub count: u32,
    pub threshold: f32,
}

/// A boosted cascade of Haar-feature trees.
#[derive(Debug, Clone)]
pub struct Cascade {
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) stages: Vec<Stage>,
    pub(crate) weaks: Vec<Weak>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) leaves: Vec<f32>,
    pub(crate) features: Vec<Feature>,
}

impl Cascade {
    /// Loads a cascade file (e.g. Debian's
    /// `/usr/share/opencv4/haarcascades/haarcascade_frontalface_default.xml`).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Cascade, CascadeError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| CascadeError::Read {
            path: path.to_owned(),
            source,
        })?;
        Cascade::from_bytes(&bytes, path)
    }

    /// Parses a cascade from the bytes of a file; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: impl AsRef<Path>) -> Result<Cascade, CascadeError> {
        let path = path.as_ref();
        let bytes = bytes.strip_prefix(&[0xEF, 0xBB, 0xBF]).unwrap_or(bytes);
        let text = match std::str::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => {
                let valid = String::from_utf8_lossy(&bytes[..e.valid_up_to()]).into_owned();
                let (line, column) = xml::line_col(&valid, valid.len());
                return Err(CascadeError::Invalid {
                    path: path.to_owned(),
                    line,
                    column,
                    message: "the file is not valid UTF-8".to_string(),
                });
            }
        };
        Cascade::parse(text, path)
    }

    /// Parses a cascade from its XML text; `path` names it in errors.
    pub fn parse(text: &str, path: impl AsRef<Path>) -> Result<Cascade, CascadeError> {
        let cx = Cx {
            text,
            path: path.as_ref(),
        };
        let root = xml::parse(text).map_err(|e| cx.invalid(e.offset, e.message))?;
        cx.cascade(&root)
    }

    /// The detection window (width, height) the cascade was trained on.
    pub fn window_size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Number of stages.
    pub fn stage_count(&self) -> usize {
        self.stages.len()
    }

    /// Number of weak classifiers over all stages.
    pub fn weak_count(&self) -> usize {
        self.weaks.len()
    }

    /// Number of features.
    pub fn feature_count(&self) -> usize {
        self.features.len()
    }

    /// Whether every weak classifier is a stump (one node, two leaves).
    pub fn is_stump_based(&self) -> bool {
        self.weaks.iter().all(|w| w.node_count == 1)
    }
}

/// Parsing context: the source text (for positions) and the file name.
struct Cx<'a> {
    text: &'a str,
    path: &'a Path,
}

impl Cx<'_> {
    fn invalid(&self, offset: usize, message: impl Into<String>) -> CascadeError {
        let (line, column) = xml::line_col(self.text, offset);
        CascadeError::Invalid {
            path: self.path.to_owned(),
            line,
            column,
            message: message.into(),
        }
    }

    fn unsupported(&self, offset: usize, message: impl Into<String>) -> CascadeError {
        let (line, column) = xml::line_col(self.text, offset);
        CascadeError::Unsupported {
            path: self.path.to_owned(),
            line,
            column,
            message: message.into(),
        }
    }

    fn required<'e>(&self, parent: &'e Element, name: &str) -> Result<&'e Element, CascadeError> {
        parent.child(name).ok_or_else(|| {
            self.invalid(
                parent.offset,
                format!("<{}> has no <{name}> element", parent.name),
            )
        })
    }

    /// The element's text as one word.
    fn word<'e>(&self, el: &'e Element) -> Result<&'e str, CascadeError> {
        let mut toks = el.tokens();
        let Some((_, word)) = toks.next() else {
            return Err(self.invalid(el.offset, format!("<{}> is empty", el.name)));
        };
        if let Some((at, extra)) = toks.next() {
            return Err(self.invalid(
                at,
                format!("<{}>: unexpected '{extra}' after '{word}'", el.name),
            ));
        }
        Ok(word)
    }

    fn int(&self, el: &Element, at: usize, tok: &str) -> Result<i64, CascadeError> {
        tok.parse::<i64>()
            .map_err(|_| self.invalid(at, format!("<{}>: '{tok}' is not an integer", el.name)))
    }

    fn real(&self, el: &Element, at: usize, tok: &str) -> Result<f32, CascadeError> {
        match tok.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v as f32),
            _ => Err(self.invalid(at, format!("<{}>: '{tok}' is not a number", el.name))),
        }
    }

    fn single_int(&self, el: &Element) -> Result<i64, CascadeError> {
        let w = self.word(el)?;
        self.int(el, el.text_offset(), w)
    }

    /// The `_` items of a sequence element.
    fn items<'e>(&self, seq: &'e Element) -> Result<&'e [Element], CascadeError> {
        if let Some(other) = seq.children.iter().find(|c| c.name != "_") {
            return Err(self.invalid(
                other.offset,
                format!(
                    "<{}> holds <{}>; a sequence holds <_> items",
                    seq.name, other.name
                ),
            ));
        }
        Ok(&seq.children)
    }

    fn cascade(&self, root: &Element) -> Result<Cascade, CascadeError> {
        if root.name != "opencv_storage" {
            return Err(self.invalid(
                root.offset,
                format!(
                    "the root element is <{}>; an OpenCV cascade file starts with <opencv_storage>",
                    root.name
                ),
            ));
        }
        // OpenCV reads the first top-level node, whatever its name.
        let Some(c) = root.children.first() else {
            return Err(self.invalid(root.offset, "<opencv_storage> is empty"));
        };
        if c.type_id.as_deref() == Some("opencv-haar-classifier")
            || (c.child("stageType").is_none() && c.child("size").is_some())
        {
            return Err(self.unsupported(
                c.offset,
                format!(
                    "<{}> is an old-format cascade (opencv-haar-classifier); only the format \
                     written by opencv_traincascade (<cascade type_id=\"opencv-cascade-classifier\">) \
                     is read",
                    c.name
                ),
            ));
        }

        let stage_type = self.required(c, "stageType")?;
        let st = self.word(stage_type)?;
        if st != "BOOST" {
            return Err(self.unsupported(
                stage_type.text_offset(),
                format!("<stageType> is '{st}'; only BOOST is supported"),
            ));
        }
        let feature_type = self.required(c, "featureType")?;
        match self.word(feature_type)? {
            "HAAR" => {}
            ft @ ("LBP" | "HOG") => {
                return Err(self.unsupported(
                    feature_type.text_offset(),
                    format!("<featureType> is {ft}; only HAAR features are supported"),
                ));
            }
            ft => {
                return Err(self.invalid(
                    feature_type.text_offset(),
                    format!("<featureType> is '{ft}'; OpenCV knows HAAR, LBP and HOG"),
                ));
            }
        }

        let mut dims = [0u32; 2];
        for (slot, name) in dims.iter_mut().zip(["width", "height"]) {
            let el = self.required(c, name)?;
            let v = self.single_int(el)?;
            if !(3..=i64::from(MAX_WINDOW)).contains(&v) {
                return Err(self.invalid(
                    el.text_offset(),
                    format!("<{name}> is {v}; the window side must be 3..={MAX_WINDOW}"),
                ));
            }
            *slot = v as u32;
        }
        let [width, height] = dims;

        let fp = self.required(c, "featureParams")?;
        if let Some(mc) = fp.child("maxCatCount") {
            let cats = self.single_int(mc)?;
            if cats != 0 {
                return Err(self.unsupported(
                    mc.text_offset(),
                    format!(
                        "<maxCatCount> is {cats}: categorical features; only ordered Haar \
                         features (maxCatCount 0) are supported"
                    ),
                ));
            }
        }

        let features_el = self.required(c, "features")?;
        let features = self.features(features_el, width, height)?;
        let stages_el = self.required(c, "stages")?;
        let mut out = Cascade {
            width,
            height,
            stages: Vec::new(),
            weaks: Vec::new(),
            nodes: Vec::new(),
            leaves: Vec::new(),
            features,
        };
        self.stages(stages_el, &mut out)?;
        Ok(out)
    }

    fn features(
        &self,
        seq: &Element,
        width: u32,
        height: u32,
    ) -> Result<Vec<Feature>, CascadeError> {
        let items = self.items(seq)?;
        if items.is_empty() {
            return Err(self.invalid(seq.offset, "<features> is empty"));
        }
        let mut features = Vec::with_capacity(items.len());
        for item in items {
            if let Some(t) = item.child("tilted") {
                let v = self.single_int(t)?;
                if v != 0 {
                    return Err(self.unsupported(
                        t.text_offset(),
                        "a tilted (45°) Haar feature; only upright features are supported",
                    ));
                }
            }
            let rects_el = self.required(item, "rects")?;
            let rects = self.items(rects_el)?;
            if rects.is_empty() || rects.len() > 3 {
                return Err(self.invalid(
                    rects_el.offset,
                    format!(
                        "<rects> has {} rectangles; a Haar feature has 1 to 3",
                        rects.len()
                    ),
                ));
            }
            let zero = HaarRect {
                x: 0,
                y: 0,
                w: 0,
                h: 0,
                weight: 0.0,
            };
            let mut f = Feature { rects: [zero; 3] };
            for (slot, r) in f.rects.iter_mut().zip(rects) {
                *slot = self.rect(r, width, height)?;
            }
            features.push(f);
        }
        Ok(features)
    }

    fn rect(&self, r: &Element, width: u32, height: u32) -> Result<HaarRect, CascadeError> {
        let toks: Vec<(usize, &str)> = r.tokens().collect();
        if toks.len() != 5 {
            return Err(self.invalid(
                r.text_offset(),
                format!(
                    "a rectangle has {} numbers; expected 'x y width height weight'",
                    toks.len()
                ),
            ));
        }
        let mut v = [0i64; 4];
        for (slot, &(at, tok)) in v.iter_mut().zip(&toks) {
            *slot = self.int(r, at, tok)?;
        }
        let weight = self.real(r, toks[4].0, toks[4].1)?;
        let [x, y, w, h] = v;
        let inside = x >= 0
            && y >= 0
            && w >= 0
            && h >= 0
            && x + w <= i64::from(width)
            && y + h <= i64::from(height);
        if !inside {
            return Err(self.invalid(
                r.text_offset(),
                format!("rectangle ({x}, {y}, {w}, {h}) is not inside the {width}x{height} window"),
            ));
        }
        Ok(HaarRect {
            x: x as u32,
            y: y as u32,
            w: w as u32,
            h: h as u32,
            weight,
        })
    }

    fn stages(&self, seq: &Element, out: &mut Cascade) -> Result<(), CascadeError> {
        let items = self.items(seq)?;
        if items.is_empty() {
            return Err(self.invalid(seq.offset, "<stages> is empty"));
        }
        let nfeatures = out.features.len();
        for stage in items {
            let thr_el = self.required(stage, "stageThreshold")?;
            let word = self.word(thr_el)?;
            let threshold = self.real(thr_el, thr_el.text_offset(), word)? - THRESHOLD_EPS;
            let weaks_el = self.required(stage, "weakClassifiers")?;
            let weaks = self.items(weaks_el)?;
            if weaks.is_empty() {
                return Err(self.invalid(weaks_el.offset, "<weakClassifiers> is empty"));
            }
            out.stages.push(Stage {
                first: out.weaks.len() as u32,
                count: weaks.len() as u32,
                threshold,
            });
            for weak in weaks {
                self.weak(weak, nfeatures, out)?;
            }
        }
        Ok(())
    }

    fn weak(
        &self,
        weak: &Element,
        nfeatures: usize,
        out: &mut Cascade,
    ) -> Result<(), CascadeError> {
        let nodes_el = self.required(weak, "internalNodes")?;
        let leaves_el = self.required(weak, "leafValues")?;
        let toks: Vec<(usize, &str)> = nodes_el.tokens().collect();
        if toks.is_empty() || !toks.len().is_multiple_of(4) {
            return Err(self.invalid(
                nodes_el.text_offset(),
                format!(
                    "<internalNodes> has {} numbers; expected 'left right featureIdx threshold' \
                     per node",
                    toks.len()
                ),
            ));
        }
        let node_count = toks.len() / 4;
        let leaves: Vec<(usize, &str)> = leaves_el.tokens().collect();
        if leaves.len() != node_count + 1 {
            return Err(self.invalid(
                leaves_el.text_offset(),
                format!(
                    "<leafValues> has {} values; a tree of {node_count} node(s) has {}",
                    leaves.len(),
                    node_count + 1
                ),
            ));
        }
        let first_node = out.nodes.len() as u32;
        let first_leaf = out.leaves.len() as u32;
        for (i, quad) in toks.chunks_exact(4).enumerate() {
            let mut ints = [0i64; 3];
            for (slot, &(at, tok)) in ints.iter_mut().zip(quad) {
                *slot = self.int(nodes_el, at, tok)?;
            }
            let [left, right, feature] = ints;
            let threshold = self.real(nodes_el, quad[3].0, quad[3].1)?;
            for (which, child, at) in [("left", left, quad[0].0), ("right", right, quad[1].0)] {
                // A child is a later node of this tree (so that evaluation always ends) or a
                // leaf of it.
                let ok = if child > 0 {
                    child > i as i64 && child < node_count as i64
                } else {
                    -child <= node_count as i64
                };
                if !ok {
                    return Err(self.invalid(
                        at,
                        format!(
                            "<internalNodes>: node {i}'s {which} child {child} is neither a later \
                             node (1..{node_count}) nor a leaf (0..=-{node_count})"
                        ),
                    ));
                }
            }
            if feature < 0 || feature >= nfeatures as i64 {
                return Err(self.invalid(
                    quad[2].0,
                    format!(
                        "<internalNodes>: feature index {feature} is outside the {nfeatures} \
                         features of <features>"
                    ),
                ));
            }
            out.nodes.push(Node {
                feature: feature as u32,
                threshold,
                left: left as i32,
                right: right as i32,
            });
        }
        for &(at, tok) in &leaves {
            out.leaves.push(self.real(leaves_el, at, tok)?);
        }
        out.weaks.push(Weak {
            first_node,
            node_count: node_count as u32,
            first_leaf,
        });
        Ok(())
    }
}
