//! `opros check` says what `opros run` will say. For generated variants of the helloworld and
//! the robot demo (instance names, periods, cores, port types, queue sizes, devices,
//! references, an application of nothing), a property test asserts: check ok ⇒ the run starts,
//! every node comes up and everything stops cleanly; check error ⇒ the run refuses before
//! starting any engine, printing every error line the check printed.

use std::path::{Path, PathBuf};
use std::process::Command;

use proptest::prelude::*;

fn opros() -> Command {
    Command::new(env!("CARGO_BIN_EXE_opros"))
}

fn example(dir: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("profiles/examples")
        .join(dir)
}

/// One variant of an example application.
#[derive(Debug, Clone)]
enum Variant {
    Hello {
        printer: &'static str,
        period: &'static str,
        core: Option<&'static str>,
        data_type: &'static str,
        queue: &'static str,
        service_reference: &'static str,
    },
    Robot {
        device: &'static str,
        deadman_ms: &'static str,
    },
    Empty,
}

/// A valid value seven times in eight, an invalid one otherwise: with six fields, about half the
/// generated applications are valid, so both sides of the property are exercised.
fn mostly(
    valid: Vec<&'static str>,
    invalid: Vec<&'static str>,
) -> impl Strategy<Value = &'static str> {
    prop_oneof![7 => prop::sample::select(valid), 1 => prop::sample::select(invalid)]
}

fn variants() -> impl Strategy<Value = Variant> {
    let core = prop_oneof![
        4 => Just(None),
        3 => prop::sample::select(vec!["0", "none", "auto"]).prop_map(Some),
        1 => prop::sample::select(vec!["99", "4096", "-1"]).prop_map(Some),
    ];
    let hello = (
        mostly(vec!["MessagePrinter", "Printer_2"], vec!["프린터", "P300"]),
        mostly(vec!["30", "50", "2.5"], vec!["0.001", "1000000000000", "0"]),
        core,
        mostly(vec!["std::string"], vec!["int"]),
        mostly(vec!["10", "1", "1024"], vec!["2000", "0"]),
        mostly(vec!["MessagePrint.xml"], vec!["MessagePrinter.xml"]),
    )
        .prop_map(
            |(printer, period, core, data_type, queue, service_reference)| Variant::Hello {
                printer,
                period,
                core,
                data_type,
                queue,
                service_reference,
            },
        );
    let robot = (
        mostly(vec!["sim"], vec!["create2:bogus", "lidar", "sim extra"]),
        mostly(vec!["300", "1000"], vec!["soon"]),
    )
        .prop_map(|(device, deadman_ms)| Variant::Robot { device, deadman_ms });
    prop_oneof![6 => hello, 3 => robot, 1 => Just(Variant::Empty)]
}

fn copy_example(name: &str, to: &Path) {
    for e in std::fs::read_dir(example(name)).expect("example directory") {
        let e = e.expect("entry");
        std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
    }
}

fn edit(path: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(path).expect("read");
    assert!(text.contains(from), "{} lacks {from}", path.display());
    std::fs::write(path, text.replace(from, to)).expect("write");
}

/// Writes the variant into `dir`; returns its application profile.
fn write(variant: &Variant, dir: &Path) -> PathBuf {
    match variant {
        Variant::Hello {
            printer,
            period,
            core,
            data_type,
            queue,
            service_reference,
        } => {
            copy_example("hello", dir);
            let app = dir.join("hello.xml");
            let printer = if *printer == "P300" {
                "P".repeat(300)
            } else {
                printer.to_string()
            };
            edit(
                &app,
                "<name>MessagePrinter</name>",
                &format!("<name>{printer}</name>"),
            );
            edit(
                &app,
                "component_name=\"MessagePrinter\"",
                &format!("component_name=\"{printer}\""),
            );
            let mp = dir.join("MessagePrinter.xml");
            edit(
                &mp,
                "<period>30</period>",
                &format!("<period>{period}</period>"),
            );
            if let Some(c) = core {
                edit(
                    &mp,
                    "<priority>51</priority>",
                    &format!("<priority>51</priority><core>{c}</core>"),
                );
            }
            edit(
                &mp,
                "<data_type>std::string</data_type>\n\t\t\t<usage>input</usage>\n\t\t\t<policy>FIFO</policy>",
                &format!(
                    "<data_type>{data_type}</data_type>\n\t\t\t<usage>input</usage>\n\t\t\t<policy>FIFO</policy>"
                ),
            );
            edit(
                &mp,
                "<policy_param name=\"size\">10</policy_param>",
                &format!("<policy_param name=\"size\">{queue}</policy_param>"),
            );
            edit(
                &mp,
                "<reference>MessagePrint.xml</reference>",
                &format!("<reference>{service_reference}</reference>"),
            );
            app
        }
        Variant::Robot { device, deadman_ms } => {
            copy_example("robot", dir);
            let rp = dir.join("RobotProcessor.xml");
            edit(
                &rp,
                "<cris_device>sim</cris_device>",
                &format!("<cris_device>{device}</cris_device>"),
            );
            let text = std::fs::read_to_string(&rp).expect("read");
            let with_property = if text.contains("name=\"deadman_ms\"") {
                regex_free_replace_property(&text, deadman_ms)
            } else {
                text.replace(
                    "<properties>",
                    &format!("<properties>\n\t\t<property name=\"deadman_ms\" type=\"int\">{deadman_ms}</property>"),
                )
            };
            std::fs::write(&rp, with_property).expect("write");
            dir.join("robot.xml")
        }
        Variant::Empty => {
            let app = dir.join("empty.xml");
            std::fs::write(
                &app,
                "<?xml version=\"1.0\"?>\n<application_profile><name>empty</name><subcomponents/><port_connections/></application_profile>\n",
            )
            .expect("write");
            app
        }
    }
}

/// Sets the value of the `deadman_ms` property element.
fn regex_free_replace_property(text: &str, value: &str) -> String {
    let start = text.find("name=\"deadman_ms\"").expect("property");
    let open = start + text[start..].find('>').expect("tag end") + 1;
    let close = open + text[open..].find('<').expect("element end");
    format!("{}{value}{}", &text[..open], &text[close..])
}

fn error_lines(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.contains(": error: ")).collect()
}

fn check_then_run(variant: &Variant) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().expect("temporary directory");
    let app = write(variant, dir.path());
    let check = opros()
        .arg("check")
        .arg(&app)
        .output()
        .expect("opros check");
    let check_err = String::from_utf8_lossy(&check.stderr).into_owned();
    let report = dir.path().join("report.json");
    let run = opros()
        .arg("run")
        .arg(&app)
        .args(["--for", "400ms", "--init-timeout", "20s", "--report"])
        .arg(&report)
        .output()
        .expect("opros run");
    let run_err = String::from_utf8_lossy(&run.stderr).into_owned();
    eprintln!("{variant:?}: check {}, run {}", check.status, run.status);
    if check.status.success() {
        prop_assert!(
            run.status.success(),
            "{variant:?}: check said ok, run failed:\n{run_err}"
        );
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&report).expect("report")).expect("JSON");
        for n in r["nodes"].as_array().expect("nodes") {
            prop_assert_eq!(&n["exit"], "exited with status 0", "{:?}: {}", variant, n);
            let comps = n["report"]["components"].as_array().expect("components");
            prop_assert!(comps.iter().all(|c| c["state"] == "Destroyed"), "{comps:?}");
        }
    } else {
        prop_assert_eq!(check.status.code(), Some(1), "{:?}: {}", variant, check_err);
        let errors = error_lines(&check_err);
        prop_assert!(
            !errors.is_empty(),
            "{variant:?}: check failed without an error line:\n{check_err}"
        );
        prop_assert_eq!(
            run.status.code(),
            Some(1),
            "{:?}: run did not refuse:\n{}",
            variant,
            run_err
        );
        prop_assert!(
            !run_err.contains("spawned"),
            "{variant:?}: run started an engine:\n{run_err}"
        );
        for e in errors {
            prop_assert!(
                run_err.contains(e),
                "{variant:?}: run did not say\n{e}\nbut\n{run_err}"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 16,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn check_ok_means_the_run_starts_and_check_error_means_run_refuses_alike(v in variants()) {
        check_then_run(&v)?;
    }
}

/// The cases the property test may not draw, each once: every kind of refusal, and the
/// examples themselves.
#[test]
fn every_refusal_of_the_issue_is_said_by_check_and_by_run() {
    let cases = [
        Variant::Hello {
            printer: "프린터",
            period: "30",
            core: None,
            data_type: "std::string",
            queue: "10",
            service_reference: "MessagePrint.xml",
        },
        Variant::Hello {
            printer: "MessagePrinter",
            period: "1000000000000",
            core: Some("99"),
            data_type: "int",
            queue: "2000",
            service_reference: "MessagePrinter.xml",
        },
        Variant::Robot {
            device: "create2:bogus",
            deadman_ms: "300",
        },
        Variant::Empty,
    ];
    for v in &cases {
        let dir = tempfile::tempdir().expect("temporary directory");
        let app = write(v, dir.path());
        let check = opros()
            .arg("check")
            .arg(&app)
            .output()
            .expect("opros check");
        assert_eq!(check.status.code(), Some(1), "{v:?}");
        if let Err(e) = check_then_run(v) {
            panic!("{e}");
        }
    }
    let ok = Variant::Hello {
        printer: "Printer_2",
        period: "50",
        core: Some("0"),
        data_type: "std::string",
        queue: "10",
        service_reference: "MessagePrint.xml",
    };
    if let Err(e) = check_then_run(&ok) {
        panic!("{e}");
    }
}
