//! `--mode component-server`: one passive component `srv` in a container, with an event input
//! `kick` (each event is echoed ×10 on the data output `echo`) and a provided `Calc` port
//! `calc` (`add`, and `slow`, answered after sleeping its argument in ms); the only commands are `events` and `quit`.

use std::io::{BufRead, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use rt_executor::port::{OutputPort, PortDirection, PortId, PortProvider};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, Event,
    ExecutionMode, ServiceRequest,
};
use test_kit::port_peer::calc::{self, Add, Slow};

use crate::fail;

struct Srv {
    kick: Option<PortId>,
    echo: Option<OutputPort<u64>>,
    events: Arc<AtomicU64>,
}

impl Component for Srv {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.kick = Some(ctx.event_input::<u64>("kick").open()?);
        self.echo = Some(ctx.data_output::<u64>("echo").open()?);
        ctx.service_provided(&calc::decl("calc", "Calc", PortDirection::Provided))
            .open()?;
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        Ok(())
    }
    fn on_event(&mut self, _: &mut Context, event: &Event<'_>) -> ComponentResult {
        let v = *event.get::<u64>()?;
        self.events.fetch_add(1, Ordering::Relaxed);
        if let Some(o) = &mut self.echo {
            o.send(v * 10)?;
        }
        Ok(())
    }
    fn on_request(&mut self, _: &mut Context, r: &mut ServiceRequest<'_>) -> ComponentResult {
        if let Some(q) = r.decode::<Add>()? {
            let sum = q.a + q.b;
            r.respond::<Add>(&sum)?;
        } else if let Some(ms) = r.decode::<Slow>()? {
            // A provider that takes its time (the callers' timeouts and cancellations).
            let ms = *ms;
            std::thread::sleep(std::time::Duration::from_millis(ms));
            r.respond::<Slow>(&ms)?;
        }
        Ok(())
    }
}

/// Runs the container on `ports` until `quit` (or stdin ends).
pub fn run(ports: Arc<dyn PortProvider>) {
    let events = Arc::new(AtomicU64::new(0));
    let mut c = Container::new(ContainerConfig {
        lock_memory: false,
        ..ContainerConfig::default()
    });
    c.set_port_provider(ports);
    let srv = Srv {
        kick: None,
        echo: None,
        events: events.clone(),
    };
    if let Err(e) = c.add(
        ComponentSpec::new("srv", ExecutionMode::Passive),
        Box::new(srv),
    ) {
        fail(&e.to_string());
    }
    if let Err(e) = c.initialize().and_then(|_| c.start()) {
        fail(&e.to_string());
    }
    let mut stdout = std::io::stdout();
    println!("ready");
    let _ = stdout.flush();
    for line in std::io::stdin().lock().lines() {
        let line = line.unwrap_or_default();
        let reply = match line.trim() {
            "events" => format!("ok events={}", events.load(Ordering::Relaxed)),
            "quit" => break,
            other => format!("error unknown command '{other}'"),
        };
        println!("{reply}");
        let _ = stdout.flush();
    }
    let _ = c.destroy();
}
