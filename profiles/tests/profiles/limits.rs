//! Ranges of numeric fields (with their reasons), applications that run nothing, profiles that
//! reference themselves, and files that are not profiles: each refused at its place.

use super::*;

/// A component `C` of the given execution semantics on its own, checked.
fn exec_error(exec: &str) -> Diagnostic {
    let d = Dir::new();
    let p = d.write("C.xml", &component("C", exec, &[]));
    let err = check_file(&p).expect_err("out of range");
    let errs = errors(&err);
    assert_eq!(errs.len(), 1, "{err}");
    errs[0].clone()
}

#[test]
fn periods_are_between_10_us_and_1_h_with_the_reason() {
    let e = exec_error("<type>periodic</type><period>0.001</period>");
    assert_eq!(e.element, "period");
    assert!(
        e.message.contains("period 1 us is shorter than 10 us") && e.message.contains("wakeup"),
        "{e}"
    );
    let e = exec_error("<type>periodic</type><period>1000000000000</period>");
    assert!(
        e.message
            .contains("longer than 3600000 ms, the longest period")
            && e.message.contains("aperiodic"),
        "{e}"
    );
    // The bounds themselves are accepted.
    let d = Dir::new();
    for (i, period) in ["0.01", "3600000"].iter().enumerate() {
        let p = d.write(
            &format!("C{i}.xml"),
            &component(
                "C",
                &format!("<type>periodic</type><period>{period}</period>"),
                &[],
            ),
        );
        assert!(check_file(&p).is_ok(), "period {period}");
    }
    let e = exec_error("<type>periodic</type><period>1</period><deadline>0.005</deadline>");
    assert_eq!(e.element, "deadline");
    assert!(e.message.contains("shorter than 10 us"), "{e}");
}

#[test]
fn a_core_beyond_any_linux_host_is_refused() {
    let e = exec_error("<type>periodic</type><period>1</period><core>4096</core>");
    assert_eq!(e.element, "core");
    assert!(
        e.message.contains("does not exist on any Linux host"),
        "{e}"
    );
}

#[test]
fn queue_sizes_and_restarts_are_bounded() {
    let d = Dir::new();
    let p = d.write(
        "C.xml",
        &component(
            "C",
            P10,
            &["<data_port><name>in</name><data_type>int</data_type><usage>input</usage><policy>FIFO</policy><policy_param name=\"size\">100000</policy_param></data_port>"],
        ),
    );
    let err = check_file(&p).expect_err("queue too large");
    let e = errors(&err)[0];
    assert!(
        e.message.contains("queue size 100000 is more than 1024")
            && e.message.contains("preallocated shared memory"),
        "{e}"
    );
    d.write("Src.xml", &component("Src", P10, &[]));
    let app = |node: &str| {
        format!(
            "<application_profile><name>a</name><nodes>{node}</nodes><subcomponents><subcomponent><name>S</name><node_id>n</node_id><reference>Src.xml</reference></subcomponent></subcomponents></application_profile>"
        )
    };
    let p = d.write("a.xml", &app("<node id=\"n\" max_restarts=\"5000\"/>"));
    let err = check_file(&p).expect_err("too many restarts");
    assert!(
        errors(&err)[0]
            .message
            .contains("max_restarts 5000 is more than 1000"),
        "{err}"
    );
    let p = d.write("b.xml", &app("<node id=\"n\" backoff_ms=\"7200000\"/>"));
    let err = check_file(&p).expect_err("backoff too long");
    assert!(
        errors(&err)[0]
            .message
            .contains("backoff_ms 7200000 ms is longer than 3600000 ms"),
        "{err}"
    );
}

#[test]
fn an_application_that_runs_nothing_is_an_error() {
    let d = Dir::new();
    let p = d.write("app.xml", &app(&[], &[]));
    assert_single_error(
        &p,
        ("app.xml", 2, 1, "application_profile"),
        &["application 'app' runs no component"],
    );
}

#[test]
fn a_service_port_referencing_its_own_component_profile_is_an_error() {
    let d = Dir::new();
    let p = d.write(
        "Self.xml",
        &component(
            "Self",
            P10,
            &["<service_port><name>svc</name><type>Calc</type><usage>provided</usage><reference>Self.xml</reference></service_port>"],
        ),
    );
    let e = assert_single_error(
        &p,
        ("Self.xml", 6, 75, "reference"),
        &["cannot reference itself"],
    );
    assert!(
        e.to_string().contains("Self.xml:6:75: error: <reference>"),
        "{e}"
    );
}

#[test]
fn files_that_are_not_regular_are_refused_without_reading_them() {
    // A character device of endless bytes: refused from its type, not read.
    let err = check_file("/dev/zero").expect_err("a device");
    assert!(
        err.to_string()
            .contains("'/dev/zero' is a device, not a profile"),
        "{err}"
    );
    // A FIFO without a writer would block an open(2): refused before opening.
    let d = Dir::new();
    let fifo = d.path("app.xml");
    let status = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo (coreutils)");
    assert!(status.success());
    let err = check_file(&fifo).expect_err("a FIFO");
    assert!(
        err.to_string().contains("is a FIFO, not a profile"),
        "{err}"
    );
    let err = check_file(d.0.path()).expect_err("a directory");
    assert!(
        err.to_string().contains("is a directory, not a profile"),
        "{err}"
    );
}

#[test]
fn reads_stop_at_the_size_limit_whatever_the_metadata_says() {
    // A sparse file: metadata says 16 MiB + 1, and so do the bytes read.
    let d = Dir::new();
    let p = d.path("big.xml");
    let f = std::fs::File::create(&p).expect("create");
    f.set_len(profiles::MAX_PROFILE_BYTES + 1).expect("sparse");
    let err = check_file(&p).expect_err("too large");
    assert!(
        err.to_string().contains("is larger than 16777216 bytes"),
        "{err}"
    );
    // A regular file whose metadata says 0 bytes but that has content (procfs) is read.
    let err = check_file("/proc/self/status").expect_err("not XML");
    assert!(
        !err.to_string().contains("larger than") && !err.to_string().contains("not a profile"),
        "{err}"
    );
}

#[test]
fn spin_us_is_whole_microseconds_up_to_half_the_period() {
    let e = exec_error("<type>periodic</type><period>1</period><spin_us>501</spin_us>");
    assert_eq!(e.element, "spin_us");
    assert!(
        e.message.contains("exceeds half the period") && e.message.contains("throttling"),
        "{e}"
    );
    let e = exec_error("<type>periodic</type><period>1</period><spin_us>0</spin_us>");
    assert!(e.message.contains("greater than 0"), "{e}");
    let e = exec_error("<type>periodic</type><period>1</period><spin_us>2.5</spin_us>");
    assert!(e.message.contains("whole number of microseconds"), "{e}");
    // Half the period is accepted, and reaches the executor's spec.
    let d = Dir::new();
    let p = d.write(
        "C.xml",
        &component(
            "C",
            "<type>periodic</type><period>1</period><spin_us>500</spin_us>",
            &[],
        ),
    );
    let c = check_file(&p).expect("half the period");
    let profiles::model::Profile::Component(c) = c.profile else {
        panic!("a component profile");
    };
    let rt_executor::ExecutionMode::Periodic(spec) = c.execution.mode else {
        panic!("{:?}", c.execution.mode);
    };
    assert_eq!(spec.spin, Some(std::time::Duration::from_micros(500)));
}
