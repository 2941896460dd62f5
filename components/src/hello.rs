//! The OPRoS helloworld: `HelloMaker` makes a message every period and sends it to
//! `MessagePrinter` over a data port, an event port and a service port (`MessagePrint.print`).
//!
//! Both run without allocating in steady state: messages are formatted into fixed buffers and
//! sent zero-copy; `MessagePrinter` writes what it receives to its standard output.

use std::io::Write as _;

use rt_executor::port::{
    Event, InputPort, MethodId, OutputPort, PendingCall, PortId, RequiredPort, ServiceMethod,
};
use rt_executor::stats::Counter;
use rt_executor::{Component, ComponentResult, Context, ServiceRequest};

/// Longest message, in bytes.
pub const MAX_MESSAGE: usize = 256;

/// `MessagePrint.print(std::string message)`: a non-blocking call without result.
pub struct Print;

impl ServiceMethod for Print {
    const NAME: &'static str = "print";
    type Request = str;
    type Response = ();
    const BLOCKING: bool = false;
    const MAX_LEN: usize = MAX_MESSAGE;
}

/// The `MessagePrint` service port type.
pub fn message_print(port: &str) -> rt_executor::port::ServiceDecl {
    rt_executor::port::ServiceDecl::new(port, "MessagePrint").method::<Print>()
}

/// The ports `HelloMaker` opens (registered with it, so that `opros check` compares profiles
/// with them).
pub fn maker_ports() -> rt_executor::registry::PortSignature {
    rt_executor::registry::PortSignature::new()
        .data_output::<str>("DataOut")
        .event_output::<str>("EventOut")
        .service_required(message_print("MessagePrint"))
}

/// The ports `MessagePrinter` opens.
pub fn printer_ports() -> rt_executor::registry::PortSignature {
    rt_executor::registry::PortSignature::new()
        .data_input::<str>("DataIn")
        .event_input::<str>("EventIn")
        .service_provided(message_print("MessagePrint"))
}

/// Formats into a fixed buffer; returns the text written (truncated to the buffer).
fn format_into<'a>(buf: &'a mut [u8; MAX_MESSAGE], args: std::fmt::Arguments<'_>) -> &'a str {
    let mut cursor = std::io::Cursor::new(&mut buf[..]);
    let _ = cursor.write_fmt(args);
    let n = cursor.position() as usize;
    // The formatter writes whole UTF-8 sequences until the buffer is full; cut at a boundary.
    let mut end = n;
    while std::str::from_utf8(&buf[..end]).is_err() {
        end -= 1;
    }
    std::str::from_utf8(&buf[..end]).unwrap_or("")
}

/// Makes "`message` N" every period and sends it as data, as an event and as a service call.
pub struct HelloMaker {
    message: String,
    count: u64,
    data: Option<OutputPort<str>>,
    event: Option<OutputPort<str>>,
    print: Option<(RequiredPort, MethodId<Print>)>,
    pending: Option<PendingCall<Print>>,
    buf: [u8; MAX_MESSAGE],
    /// Calls answered (counter `answered`).
    answered: Counter,
    /// Calls that failed: no provider, timeout, rejected (counter `failed`).
    failed: Counter,
}

impl HelloMaker {
    /// A maker of "`message` N".
    pub fn new(message: &str) -> Self {
        HelloMaker {
            message: message.to_string(),
            count: 0,
            data: None,
            event: None,
            print: None,
            pending: None,
            buf: [0; MAX_MESSAGE],
            answered: Counter::default(),
            failed: Counter::default(),
        }
    }
}

impl Component for HelloMaker {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        if let Some(m) = ctx.properties().get("message") {
            self.message = m.to_string();
        }
        self.data = Some(
            ctx.data_output::<str>("DataOut")
                .max_len(MAX_MESSAGE)
                .open()?,
        );
        self.event = Some(
            ctx.event_output::<str>("EventOut")
                .max_len(MAX_MESSAGE)
                .open()?,
        );
        let port = ctx
            .service_required(&message_print("MessagePrint"))
            .open()?;
        let m = port.method::<Print>()?;
        self.print = Some((port, m));
        self.answered = ctx.counter("answered");
        self.failed = ctx.counter("failed");
        Ok(())
    }

    /// `message` can be changed while it runs (`opros ctl APP maker set message=...`): the
    /// next message has the new text. Refused when it would not fit a message with its number.
    fn on_property_changed(
        &mut self,
        _ctx: &mut Context,
        name: &str,
        value: &str,
    ) -> ComponentResult {
        if name == "message" {
            if value.len() + 21 > MAX_MESSAGE {
                return Err(rt_executor::ComponentError::Failed(
                    "a message of more than 235 bytes does not fit with its number",
                ));
            }
            self.message = value.to_string();
        }
        Ok(())
    }

    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.count += 1;
        let text = format_into(
            &mut self.buf,
            format_args!("{} {}", self.message, self.count),
        );
        if let Some(d) = &mut self.data {
            d.send_str(text)?;
        }
        if let Some(e) = &mut self.event {
            e.send_str(text)?;
        }
        if let Some((port, m)) = &mut self.print {
            // The previous non-blocking call: collect its result, if any.
            if let Some(p) = &self.pending {
                match port.poll(p) {
                    Ok(Some(())) => {
                        self.answered.incr();
                        self.pending = None;
                    }
                    Ok(None) => {}
                    Err(_) => {
                        self.failed.incr();
                        self.pending = None;
                    }
                }
            }
            if let Some(p) = self.pending.take() {
                // Still unanswered a period later: forget it.
                self.failed.incr();
                port.cancel(p);
            }
            match port.call_nonblocking(*m, text) {
                Ok(p) => self.pending = Some(p),
                Err(_) => self.failed.incr(),
            }
        }
        Ok(())
    }
}

/// Prints what arrives on its data input, its event input and its `MessagePrint` service.
#[derive(Default)]
pub struct MessagePrinter {
    data: Option<InputPort<str>>,
    event: Option<PortId>,
    service: Option<PortId>,
    /// Messages printed, by port kind (counters `data`, `events`, `calls`).
    printed: [Counter; 3],
}

impl Component for MessagePrinter {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.data = Some(
            ctx.data_input::<str>("DataIn")
                .max_len(MAX_MESSAGE)
                .open()?,
        );
        self.event = Some(
            ctx.event_input::<str>("EventIn")
                .max_len(MAX_MESSAGE)
                .open()?,
        );
        self.service = Some(
            ctx.service_provided(&message_print("MessagePrint"))
                .open()?,
        );
        self.printed = [
            ctx.counter("data"),
            ctx.counter("events"),
            ctx.counter("calls"),
        ];
        Ok(())
    }

    fn on_execute(&mut self, ctx: &mut Context) -> ComponentResult {
        if let Some(d) = &mut self.data {
            while let Some(s) = d.receive()? {
                println!("{}: data    {}", ctx.name(), s.as_str()?);
                self.printed[0].incr();
            }
        }
        Ok(())
    }

    fn on_event(&mut self, ctx: &mut Context, event: &Event<'_>) -> ComponentResult {
        println!("{}: event   {}", ctx.name(), event.get::<str>()?);
        self.printed[1].incr();
        Ok(())
    }

    fn on_request(
        &mut self,
        ctx: &mut Context,
        request: &mut ServiceRequest<'_>,
    ) -> ComponentResult {
        if let Some(text) = request.decode::<Print>()? {
            println!("{}: service {}", ctx.name(), text);
            self.printed[2].incr();
            request.respond::<Print>(&())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formatting_truncates_at_a_character_boundary() {
        let mut buf = [0u8; MAX_MESSAGE];
        assert_eq!(
            format_into(&mut buf, format_args!("Hello {}", 7)),
            "Hello 7"
        );
        let long = "é".repeat(200);
        let s = format_into(&mut buf, format_args!("{long}"));
        assert!(s.len() <= MAX_MESSAGE && s.chars().all(|c| c == 'é'));
    }
}
