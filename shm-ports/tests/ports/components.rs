//! Two containers in two processes: events, data and calls through the component layer.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rt_executor::port::{
    InputPolicy, InputPort, MethodId, OutputPort, PortDirection, RequiredPort,
};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, ExecutionMode,
};
use shm_ports::{Connection, ShmPorts};
use test_kit::port_peer::calc::{Add, AddReq};
use test_kit::port_peer::{REPLY_WAIT, field};

use super::{Ns, args, calc, spawn};

struct Cli {
    kick: Option<OutputPort<u64>>,
    echo: Option<InputPort<u64>>,
    calc: Option<RequiredPort>,
    add: Option<MethodId<Add>>,
    step: u64,
    log: Arc<Mutex<(Vec<u64>, Vec<u64>)>>,
}

impl Component for Cli {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.kick = Some(ctx.event_output::<u64>("kick").open()?);
        self.echo = Some(ctx.data_input::<u64>("echo").open()?);
        let calc = ctx
            .service_required(&calc("calc", PortDirection::Required))
            .open()?;
        self.add = Some(calc.method::<Add>()?);
        self.calc = Some(calc);
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        let (Some(kick), Some(echo), Some(calc), Some(add)) =
            (&mut self.kick, &mut self.echo, &mut self.calc, self.add)
        else {
            return Ok(());
        };
        let mut log = self.log.lock().unwrap();
        while let Some(s) = echo.receive()? {
            log.1.push(*s);
        }
        if self.step < 20 {
            kick.send(self.step)?;
            let sum = calc.call(
                add,
                &AddReq {
                    a: self.step,
                    b: 1000,
                },
                Duration::from_secs(30),
            )?;
            log.0.push(sum);
            self.step += 1;
        }
        Ok(())
    }
}

#[test]
fn two_containers_in_two_processes_events_data_and_calls() {
    let ns = Ns::new("containers");
    let c = [
        "--conn",
        "e:cli.kick=srv.kick",
        "--conn",
        "d:srv.echo=cli.echo@fifo64",
        "--conn",
        "s:cli.calc=srv.calc",
    ];
    let mut srv = spawn(
        &ns,
        &args(&[&c[..], &["--mode", "component-server"]].concat()),
    );
    let ports = ShmPorts::builder()
        .namespace(&ns.0)
        .connections([
            Connection::event(("cli", "kick"), ("srv", "kick")),
            Connection::data(("srv", "echo"), ("cli", "echo"))
                .with_queue(InputPolicy::Fifo { size: 64 }),
            Connection::service(("cli", "calc"), ("srv", "calc")),
        ])
        .declarations("srv", Default::default())
        .create()
        .unwrap();
    let log = Arc::new(Mutex::new((Vec::new(), Vec::new())));
    let mut container = Container::new(ContainerConfig {
        lock_memory: false,
        ..ContainerConfig::default()
    });
    container.set_port_provider(Arc::new(ports));
    let cli = Cli {
        kick: None,
        echo: None,
        calc: None,
        add: None,
        step: 0,
        log: log.clone(),
    };
    container
        .add(
            ComponentSpec::new("cli", ExecutionMode::non_periodic()),
            Box::new(cli),
        )
        .unwrap();
    container.initialize().unwrap();
    container.start().unwrap();
    let until = Instant::now() + REPLY_WAIT;
    loop {
        let done = {
            let g = log.lock().unwrap();
            g.0.len() == 20 && g.1.len() == 20
        };
        if done || Instant::now() > until {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    container.stop().unwrap();
    let g = log.lock().unwrap();
    // Every call answered by the other container's on_request.
    assert_eq!(g.0, (0..20).map(|i| i + 1000).collect::<Vec<_>>());
    // Every event reached the other container's on_event, which echoed value × 10.
    assert_eq!(g.1, (0..20).map(|i| i * 10).collect::<Vec<_>>());
    assert_eq!(field(&srv.cmd("events"), "events"), 20);
}
