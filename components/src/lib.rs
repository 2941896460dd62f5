#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod hello;
pub mod robot;
pub mod soak;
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
    robot::register(r);
    soak::register(r);
}
