//! The component search path: bare references found in an OPRoS workspace.

use profiles::{LoadOptions, check_file_with, load_plan_with};

use super::*;

fn workspace() -> PathBuf {
    manifest().join("tests/data/opros-workspace")
}

fn with_workspace() -> LoadOptions {
    LoadOptions {
        component_path: vec![workspace()],
    }
}

#[test]
fn without_the_search_path_a_workspace_application_does_not_load_and_says_why() {
    let app = workspace().join("HelloApp/profile/HelloApp.xml");
    let err = check_file(&app).expect_err("components elsewhere");
    let first = errors(&err)[0].to_string();
    assert!(
        first.contains("cannot find")
            && first.contains("HelloMaker.xml")
            && first.contains("--components DIR or OPROS_COMPONENT_PATH"),
        "{first}"
    );
}

#[test]
fn a_workspace_application_loads_with_its_components_from_their_directories() {
    let app = workspace().join("HelloApp/profile/HelloApp.xml");
    let (plan, warnings) =
        load_plan_with(&app, &with_workspace()).unwrap_or_else(|e| panic!("{e}"));
    assert!(warnings.is_empty(), "{warnings:?}");
    let printer = plan.component("MessagePrinter").expect("printer");
    // Found in a component directory named otherwise than the component.
    assert!(
        printer
            .profile
            .ends_with("MessagePrinter_V1.0/profile/MessagePrinter.xml"),
        "{}",
        printer.profile.display()
    );
    // Its service port's reference is resolved beside it, and lowered with its methods.
    let port = printer
        .ports
        .iter()
        .find(|p| p.name == "MessagePrint")
        .expect("service port");
    assert_eq!(port.methods.len(), 1);
    assert_eq!(plan.connections.len(), 3);
}

#[test]
fn a_workspace_composite_finds_its_members_too() {
    let app = workspace().join("HelloComposite/profile/HelloComposite.xml");
    let (plan, _) = load_plan_with(&app, &with_workspace()).unwrap_or_else(|e| panic!("{e}"));
    let names: Vec<&str> = plan.components.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["HelloMaker", "Printers.Printer"]);
    assert_eq!(plan.composites.len(), 1);
    // The composite alone, from its own directory.
    let c = workspace().join("Printers/profile/Printers.xml");
    assert!(check_file_with(&c, &with_workspace()).is_ok());
}

#[test]
fn the_search_path_is_searched_in_order_and_an_ambiguity_is_an_error() {
    let first = Dir::new();
    let second = Dir::new();
    let src = component("Src", P10, &[]);
    std::fs::create_dir_all(first.path("A/profile")).expect("dir");
    std::fs::write(first.path("A/profile/Src.xml"), &src).expect("write");
    second.write("Src.xml", &src);
    let app_dir = Dir::new();
    let app_file = app_dir.write("app.xml", &app(&[("S", "Src.xml")], &[]));
    // The first directory of the path wins.
    let options = LoadOptions {
        component_path: vec![first.0.path().to_path_buf(), second.0.path().to_path_buf()],
    };
    let (plan, _) = load_plan_with(&app_file, &options).unwrap_or_else(|e| panic!("{e}"));
    assert!(plan.components[0].profile.ends_with("A/profile/Src.xml"));
    // Two component directories holding it: an error naming both.
    std::fs::create_dir_all(first.path("B/profile")).expect("dir");
    std::fs::write(first.path("B/profile/Src.xml"), &src).expect("write");
    let err = load_plan_with(&app_file, &options).expect_err("ambiguous");
    let e = errors(&err)[0].to_string();
    assert!(
        e.contains("is found more than once")
            && e.contains("A/profile/Src.xml")
            && e.contains("B/profile/Src.xml"),
        "{e}"
    );
    // A reference with a directory part is never searched.
    let p = app_dir.write("app2.xml", &app(&[("S", "sub/Src.xml")], &[]));
    let err = load_plan_with(&p, &options).expect_err("not beside");
    let e = errors(&err)[0].to_string();
    assert!(
        e.contains("cannot find") && !e.contains("component path"),
        "{e}"
    );
}
