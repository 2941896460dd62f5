//! A host binary of one's own: the platform's components plus `Blinker` and `BlinkCounter`,
//! defined here. `custom-host run app/blink.xml --for 3s` runs an application that uses them,
//! with every `opros` command (`check`, `run`, `components`, ...).

use rt_executor::port::{InputPort, OutputPort};
use rt_executor::stats::Counter;
use rt_executor::{Component, ComponentResult, Context};

/// Toggles an LED state every period and publishes it on `led` (1: on).
struct Blinker {
    on: bool,
    led: Option<OutputPort<u8>>,
}

impl Component for Blinker {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.led = Some(ctx.data_output::<u8>("led").open()?);
        Ok(())
    }

    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        self.on = !self.on;
        if let Some(p) = &mut self.led {
            p.send(u8::from(self.on))?;
        }
        Ok(())
    }
}

/// Counts the LED's rising edges.
#[derive(Default)]
struct BlinkCounter {
    led: Option<InputPort<u8>>,
    last: u8,
    rising: Counter,
}

impl Component for BlinkCounter {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.led = Some(ctx.data_input::<u8>("led").open()?);
        self.rising = ctx.counter("rising_edges");
        Ok(())
    }

    fn on_execute(&mut self, _ctx: &mut Context) -> ComponentResult {
        if let Some(p) = &mut self.led {
            while let Some(s) = p.receive()? {
                if *s == 1 && self.last == 0 {
                    self.rising.incr();
                }
                self.last = *s;
            }
        }
        Ok(())
    }
}

fn main() -> std::process::ExitCode {
    // The platform's components, then ours: nothing in the platform's crates changes.
    let mut registry = opros::default_registry();
    registry.component("Blinker", "toggles an LED every period", |_| {
        Ok(Box::new(Blinker {
            on: false,
            led: None,
        }))
    });
    registry.component("BlinkCounter", "counts the LED's rising edges", |_| {
        Ok(Box::new(BlinkCounter::default()))
    });
    opros::cli::main(registry)
}
