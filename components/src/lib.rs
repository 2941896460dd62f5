//! Reusable components of the OPRoS platform.
//!
//! * [`hello`]: the OPRoS helloworld (`HelloMaker`, `MessagePrinter`).
//! * [`robot`]: robot components over CRIS (`RobotProcessor`, `BumperSensor`, `Cruise`).
//! * [`vision`]: a Viola-Jones face detector over OpenCV's Haar cascades (`FaceDetector`).
//!
//! [`register`] adds every component type of this crate to a registry, under the names their
//! profiles use.
#![forbid(unsafe_code)]

pub mod hello;
pub mod latency;
pub mod robot;
pub mod vision;

use rt_executor::registry::Registry;

/// Registers every component type of this crate.
pub fn register(r: &mut Registry) {
    r.component(
        "HelloMaker",
        "OPRoS helloworld: sends a message as data, event and service call every period",
        |i| {
            let message = i.properties.get("message").unwrap_or("Hello World");
            Ok(Box::new(hello::HelloMaker::new(message)))
        },
    )
    .ports(hello::maker_ports());
    r.component(
        "MessagePrinter",
        "OPRoS helloworld: prints what arrives on its data, event and service ports",
        |_| Ok(Box::new(hello::MessagePrinter::default())),
    )
    .ports(hello::printer_ports());
    latency::register(r);
    robot::register(r);
}
