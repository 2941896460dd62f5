//! `opros new NAME`: a new crate with a component skeleton, its profiles and a host binary.

use std::path::{Path, PathBuf};

/// Options of `opros new`.
#[derive(Debug, clap::Args)]
pub struct NewArgs {
    /// The crate (and directory) name.
    pub name: String,
    /// The component type to create (CamelCase).
    #[arg(long, default_value = "MyComponent")]
    pub component: String,
    /// Where to create the crate (default: ./NAME).
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// Path of the OPRoS platform's source (the directory with its workspace Cargo.toml).
    #[arg(long)]
    pub platform: Option<PathBuf>,
}

fn valid_ident(s: &str, camel: bool) -> bool {
    let mut chars = s.chars();
    let Some(first) = chars.next() else {
        return false;
    };
    let first_ok = if camel {
        first.is_ascii_uppercase()
    } else {
        first.is_ascii_lowercase()
    };
    first_ok && chars.all(|c| c.is_ascii_alphanumeric() || (!camel && (c == '_' || c == '-')))
}

/// Rust's keywords, strict and reserved (edition 2024): no crate, module or type may be one.
const KEYWORDS: &[&str] = &[
    "as", "async", "await", "break", "const", "continue", "crate", "dyn", "else", "enum", "extern",
    "false", "fn", "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub",
    "ref", "return", "self", "Self", "static", "struct", "super", "trait", "true", "type",
    "unsafe", "use", "where", "while", "abstract", "become", "box", "do", "final", "gen", "macro",
    "override", "priv", "try", "typeof", "unsized", "virtual", "yield",
];

/// Rust's built-in libraries: a crate named like one shadows it.
const BUILTIN_CRATES: &[&str] = &["alloc", "core", "proc_macro", "std", "test"];

/// Directories cargo makes in a target directory; cargo refuses packages named like them.
const CARGO_DIRS: &[&str] = &["build", "deps", "examples", "incremental"];

/// The packages (and libraries) the generated crate depends on.
const DEPENDENCIES: &[&str] = &["opros", "opros_rt_executor", "rt_executor"];

/// Names the generated code uses unqualified: Rust's prelude (what it uses and what a reader
/// would expect to keep its meaning) and what the component's module imports.
const USED_NAMES: &[&str] = &[
    "Box",
    "Clone",
    "Copy",
    "Default",
    "Drop",
    "Eq",
    "Err",
    "Extend",
    "Fn",
    "FnMut",
    "FnOnce",
    "From",
    "Into",
    "IntoIterator",
    "Iterator",
    "None",
    "Ok",
    "Option",
    "Ord",
    "PartialEq",
    "PartialOrd",
    "Result",
    "Send",
    "Sized",
    "Some",
    "String",
    "Sync",
    "ToOwned",
    "ToString",
    "TryFrom",
    "TryInto",
    "Unpin",
    "Vec",
    "InputPort",
    "OutputPort",
    "Counter",
    "Component",
    "ComponentError",
    "ComponentResult",
    "Context",
    "Fault",
    "Properties",
];

/// Why cargo or Rust would refuse `name` as the package name of the new crate (its syntax is
/// checked apart), if it would.
fn crate_name_refusal(name: &str) -> Option<&'static str> {
    let normalised = name.replace('-', "_");
    if KEYWORDS.contains(&normalised.as_str()) {
        Some("it is a Rust keyword")
    } else if BUILTIN_CRATES.contains(&normalised.as_str()) {
        Some("it is the name of a Rust built-in library")
    } else if CARGO_DIRS.contains(&normalised.as_str()) {
        Some("cargo names a directory of its build output so")
    } else if DEPENDENCIES.contains(&normalised.as_str()) {
        Some("the new crate depends on a package of that name")
    } else {
        None
    }
}

/// Why `component` cannot name the generated type, its module (`snake(component)`) or its
/// file, if it cannot; `registered` are the component types the host binary already has.
fn component_name_refusal(component: &str, registered: &[String]) -> Option<String> {
    let module = snake(component);
    if KEYWORDS.contains(&component) {
        Some("it is a Rust keyword".into())
    } else if KEYWORDS.contains(&module.as_str()) {
        Some(format!("its module '{module}' would be a Rust keyword"))
    } else if ["main", "opros", "rt_executor"]
        .iter()
        .chain(BUILTIN_CRATES)
        .any(|n| *n == module)
    {
        Some(format!(
            "its module '{module}' would shadow a name the host binary uses"
        ))
    } else if USED_NAMES.contains(&component) {
        Some("the generated code uses that name for something else".into())
    } else if registered.iter().any(|r| r == component) {
        Some("a component type of that name is already registered (`opros components`)".into())
    } else {
        None
    }
}

fn snake(camel: &str) -> String {
    let mut out = String::new();
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

/// The files of a new crate, relative to its directory.
pub fn skeleton(name: &str, component: &str, platform: &Path) -> Vec<(PathBuf, String)> {
    let module = snake(component);
    let platform = platform.display().to_string();
    vec![
        (PathBuf::from("Cargo.toml"), cargo_toml(name, &platform)),
        (
            PathBuf::from("src/main.rs"),
            main_rs(name, &module, component),
        ),
        (
            PathBuf::from(format!("src/{module}.rs")),
            component_rs(component),
        ),
        (
            PathBuf::from(format!("profiles/{component}.xml")),
            component_profile(component),
        ),
        (
            PathBuf::from("profiles/app.xml"),
            app_profile(name, component),
        ),
        (PathBuf::from("README.md"), readme(name, &module, component)),
        (PathBuf::from(".gitignore"), "/target\n".to_string()),
    ]
}

/// `Cargo.toml`: the crate with the platform as path dependencies.
fn cargo_toml(name: &str, platform: &str) -> String {
    format!(
        r#"[package]
name = "{name}"
version = "0.1.0"
edition = "2024"
publish = false

[dependencies]
opros = {{ path = "{platform}" }}
opros-rt-executor = {{ path = "{platform}/rt-executor" }}

# Debug builds that still hold a 1 kHz period, with line tables for backtraces and no debug
# information for dependencies (the platform's own settings, so a shared target directory
# reuses the platform's compiled dependencies).
[profile.dev]
opt-level = 1
debug = "line-tables-only"

[profile.dev.package."*"]
debug = false

[profile.release]
debug = 1
codegen-units = 4
"#
    )
}

/// `src/main.rs`: the host binary, the platform's registry plus the new component.
fn main_rs(name: &str, module: &str, component: &str) -> String {
    format!(
        r#"//! The host binary of `{name}`: the platform's components plus this crate's.
//!
//! `cargo run --release -- run profiles/app.xml --for 5s` runs the application; every `opros`
//! command (`check`, `run`, `components`, `latency`, `cris`) is available.

mod {module};

fn main() -> std::process::ExitCode {{
    let mut registry = opros::default_registry();
    registry.component("{component}", "{component} (from {name})", |i| {{
        Ok(Box::new({module}::{component}::new(i.properties)?))
    }});
    opros::cli::main(registry)
}}
"#
    )
}

/// The component with every lifecycle callback.
fn component_rs(component: &str) -> String {
    format!(
        r#"//! `{component}`: a periodic component with one data input and one data output.

use rt_executor::port::{{InputPort, OutputPort}};
use rt_executor::stats::Counter;
use rt_executor::{{Component, ComponentError, ComponentResult, Context, Fault, Properties}};

/// Reads `input`, scales it by the property `gain`, writes `output`.
pub struct {component} {{
    gain: f64,
    input: Option<InputPort<f64>>,
    output: Option<OutputPort<f64>>,
    processed: Counter,
}}

impl {component} {{
    /// Reads the properties of the profile.
    pub fn new(properties: &Properties) -> Result<Self, ComponentError> {{
        Ok({component} {{
            gain: properties.parse_or("gain", 1.0)?,
            input: None,
            output: None,
            processed: Counter::default(),
        }})
    }}
}}

impl Component for {component} {{
    /// Created → Ready: open ports and allocate everything the cycle needs.
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {{
        self.input = Some(ctx.data_input::<f64>("input").open()?);
        self.output = Some(ctx.data_output::<f64>("output").open()?);
        self.processed = ctx.counter("processed");
        Ok(())
    }}

    /// Ready/Inactive → Active.
    fn on_start(&mut self, _ctx: &mut Context) -> ComponentResult {{
        Ok(())
    }}

    /// Phase 1 of every cycle. No allocation, locking or logging here.
    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {{
        if let (Some(input), Some(output)) = (&mut self.input, &mut self.output) {{
            while let Some(x) = input.receive()? {{
                output.send(*x * self.gain)?;
                self.processed.incr();
            }}
        }}
        Ok(())
    }}

    /// Phase 2: runs after every component of the executor has run `on_execute`.
    fn on_update(&mut self, _ctx: &mut Context) -> ComponentResult {{
        Ok(())
    }}

    /// Active → Inactive.
    fn on_stop(&mut self, _ctx: &mut Context) -> ComponentResult {{
        Ok(())
    }}

    /// A callback failed; the component is in Error.
    fn on_error(&mut self, _ctx: &mut Context, _fault: &Fault) -> ComponentResult {{
        Ok(())
    }}

    /// Error → Ready.
    fn on_recover(&mut self, _ctx: &mut Context) -> ComponentResult {{
        Ok(())
    }}

    /// → Destroyed: release what `on_initialize` took.
    fn on_destroy(&mut self, _ctx: &mut Context) -> ComponentResult {{
        Ok(())
    }}
}}
"#
    )
}

/// The component's profile.
fn component_profile(component: &str) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>{component}</name>
	<description>Scales its input by a gain</description>
	<execution_semantics>
		<type>periodic</type>
		<period>10</period>
		<priority>50</priority>
		<policy>SCHED_FIFO</policy>
		<overrun_policy>migrate</overrun_policy>
	</execution_semantics>
	<properties>
		<property name="gain" type="double">2.0</property>
	</properties>
	<ports>
		<data_port>
			<name>input</name>
			<data_type>double</data_type>
			<usage>input</usage>
			<policy>FIFO</policy>
			<policy_param name="size">16</policy_param>
		</data_port>
		<data_port>
			<name>output</name>
			<data_type>double</data_type>
			<usage>output</usage>
		</data_port>
	</ports>
</component_profile>
"#
    )
}

/// An application of two instances on two nodes.
fn app_profile(name: &str, component: &str) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<!-- Two {component}s in a chain, on two nodes (two engine processes). -->
<application_profile>
	<name>{name}</name>
	<description>A chain of two {component}s</description>
	<subcomponents>
		<subcomponent>
			<node_id>first</node_id>
			<name>A</name>
			<reference>{component}.xml</reference>
		</subcomponent>
		<subcomponent>
			<node_id>second</node_id>
			<name>B</name>
			<reference>{component}.xml</reference>
		</subcomponent>
	</subcomponents>
	<port_connections>
		<port_connection port_type="data">
			<source component_name="A" port_name="output"/>
			<target component_name="B" port_name="input"/>
		</port_connection>
	</port_connections>
</application_profile>
"#
    )
}

/// `README.md`.
fn readme(name: &str, module: &str, component: &str) -> String {
    format!(
        "# {name}\n\nA component crate for the OPRoS platform, made by `opros new`.\n\n\
         - `src/{module}.rs`: the `{component}` component (every lifecycle callback).\n\
         - `src/main.rs`: the host binary: the platform's components plus `{component}`.\n\
         - `profiles/{component}.xml`: its component profile; `profiles/app.xml`: an application.\n\n\
         ```sh\ncargo run --release -- check profiles/app.xml\n\
         cargo run --release -- run profiles/app.xml --for 5s --report report.json\n```\n"
    )
}

/// Why `opros new` made no crate.
#[derive(Debug, thiserror::Error)]
pub enum NewError {
    /// The crate name is not one.
    #[error(
        "'{0}' is not a crate name: use lower case letters, digits, '_' or '-', starting with a letter"
    )]
    CrateName(String),
    /// The crate name is one cargo or Rust refuses.
    #[error("'{name}' cannot name a crate: {reason}")]
    CrateNameRefused {
        /// The name given.
        name: String,
        /// Why.
        reason: &'static str,
    },
    /// The component type name is not one.
    #[error("'{0}' is not a component type name: use CamelCase letters and digits")]
    ComponentName(String),
    /// The component type name would not compile or would replace a registered type.
    #[error("'{name}' cannot name a new component type: {reason}")]
    ComponentNameRefused {
        /// The name given.
        name: String,
        /// Why.
        reason: String,
    },
    /// This binary was not built from the platform's source and `--platform` is missing.
    #[error("pass --platform with the path of the OPRoS platform's source")]
    NoPlatform,
    /// The platform path does not exist.
    #[error("platform path {}", path.display())]
    Platform {
        /// The path given.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The target directory has files.
    #[error("{} exists and is not empty", .0.display())]
    NotEmpty(PathBuf),
    /// A directory or file could not be written.
    #[error("cannot {what} {}", path.display())]
    Write {
        /// `create` (a directory) or `write` (a file).
        what: &'static str,
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Writes the crate; `registered` are the component types of the host binary (a new type may
/// not replace one).
pub fn run(args: NewArgs, registered: &[String]) -> Result<bool, NewError> {
    if !valid_ident(&args.name, false) {
        return Err(NewError::CrateName(args.name));
    }
    if let Some(reason) = crate_name_refusal(&args.name) {
        return Err(NewError::CrateNameRefused {
            name: args.name,
            reason,
        });
    }
    if !valid_ident(&args.component, true) {
        return Err(NewError::ComponentName(args.component));
    }
    if let Some(reason) = component_name_refusal(&args.component, registered) {
        return Err(NewError::ComponentNameRefused {
            name: args.component,
            reason,
        });
    }
    let platform = match args.platform {
        Some(p) => p,
        None => {
            let built = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
            if !built.join("rt-executor").is_dir() {
                return Err(NewError::NoPlatform);
            }
            built
        }
    };
    let platform = platform
        .canonicalize()
        .map_err(|source| NewError::Platform {
            path: platform.clone(),
            source,
        })?;
    let dir = args.path.unwrap_or_else(|| PathBuf::from(&args.name));
    if dir.exists()
        && dir
            .read_dir()
            .map(|mut d| d.next().is_some())
            .unwrap_or(true)
    {
        return Err(NewError::NotEmpty(dir));
    }
    for (rel, text) in skeleton(&args.name, &args.component, &platform) {
        let path = dir.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|source| NewError::Write {
                what: "create",
                path: parent.to_path_buf(),
                source,
            })?;
        }
        std::fs::write(&path, text).map_err(|source| NewError::Write {
            what: "write",
            path: path.clone(),
            source,
        })?;
        println!("created {}", path.display());
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_checked_and_converted() {
        assert!(valid_ident("my_robot", false));
        assert!(!valid_ident("My robot", false));
        assert!(valid_ident("LidarFilter", true));
        assert!(!valid_ident("lidar", true));
        assert_eq!(snake("LidarFilter"), "lidar_filter");
    }

    #[test]
    fn names_cargo_or_rust_refuse_are_refused_with_the_reason() {
        for (name, reason) in [
            ("self", "keyword"),
            ("fn", "keyword"),
            ("gen", "keyword"),
            ("test", "built-in library"),
            ("std", "built-in library"),
            ("proc-macro", "built-in library"),
            ("deps", "build output"),
            ("opros", "depends on"),
            ("opros-rt-executor", "depends on"),
            ("rt_executor", "depends on"),
        ] {
            let r = crate_name_refusal(name);
            assert!(r.is_some_and(|r| r.contains(reason)), "{name}: {r:?}");
        }
        for name in [
            "my_robot",
            "self_driving",
            "opros_demo",
            "tests",
            "my-robot",
        ] {
            assert_eq!(crate_name_refusal(name), None, "{name}");
        }
    }

    #[test]
    fn component_names_that_break_the_code_or_shadow_a_type_are_refused() {
        let registered = vec!["MessagePrinter".to_string(), "HelloMaker".to_string()];
        for (name, reason) in [
            ("Self", "keyword"),
            ("Type", "module 'type'"),
            ("Mod", "module 'mod'"),
            ("Main", "shadow"),
            ("Opros", "shadow"),
            ("RtExecutor", "shadow"),
            ("Std", "shadow"),
            ("Result", "uses that name"),
            ("Context", "uses that name"),
            ("MessagePrinter", "already registered"),
        ] {
            let r = component_name_refusal(name, &registered);
            assert!(
                r.as_deref().is_some_and(|r| r.contains(reason)),
                "{name}: {r:?}"
            );
        }
        for name in ["LidarFilter", "SelfTest", "Typed", "MessagePrinter2"] {
            assert_eq!(component_name_refusal(name, &registered), None, "{name}");
        }
    }
}
