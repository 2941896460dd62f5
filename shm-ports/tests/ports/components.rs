//! Two containers in two processes: events, data and calls through the component layer.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rt_executor::port::{
    InputPolicy, InputPort, MethodId, OutputPort, PortCallError, PortDirection, RequiredPort,
};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Container, ContainerConfig, Context, ExecutionMode,
};
use shm_ports::{Connection, ShmPorts};
use test_kit::port_peer::calc::{Add, AddReq, Slow};
use test_kit::port_peer::{REPLY_WAIT, field};

use super::{Ns, args, calc, spawn};

struct Cli {
    kick: Option<OutputPort<u64>>,
    echo: Option<InputPort<u64>>,
    calc: Option<RequiredPort>,
    add: Option<MethodId<Add>>,
    slow: Option<MethodId<Slow>>,
    step: u64,
    log: Arc<Mutex<Log>>,
}

/// What the calling container saw.
#[derive(Default)]
struct Log {
    /// Answers of the blocking calls.
    sums: Vec<u64>,
    /// Echoed events.
    echoes: Vec<u64>,
    /// The non-blocking calls waited for with `RequiredPort::wait`: answered, timed out,
    /// cancelled then followed by another call.
    waited: Vec<Result<u64, PortCallError>>,
    /// How long the timed-out wait took.
    timed_out_after: Option<Duration>,
}

impl Component for Cli {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.kick = Some(ctx.event_output::<u64>("kick").open()?);
        self.echo = Some(ctx.data_input::<u64>("echo").open()?);
        let calc = ctx
            .service_required(&calc("calc", PortDirection::Required))
            .open()?;
        self.add = Some(calc.method::<Add>()?);
        self.slow = Some(calc.method::<Slow>()?);
        self.calc = Some(calc);
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        let (Some(kick), Some(echo), Some(calc), Some(add), Some(slow)) = (
            &mut self.kick,
            &mut self.echo,
            &mut self.calc,
            self.add,
            self.slow,
        ) else {
            return Ok(());
        };
        let mut log = self.log.lock().unwrap();
        while let Some(s) = echo.receive()? {
            log.echoes.push(*s);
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
            log.sums.push(sum);
            self.step += 1;
        } else if self.step == 20 {
            self.step += 1;
            // A non-blocking call, then the port's wait: answered.
            let p = calc.call_nonblocking(add, &AddReq { a: 7, b: 35 })?;
            log.waited.push(calc.wait(p, Duration::from_secs(30)));
            // A provider slower than the wait: it times out, not before its timeout.
            let p = calc.call_nonblocking(slow, &1500)?;
            let t0 = Instant::now();
            log.waited.push(calc.wait(p, Duration::from_millis(100)));
            log.timed_out_after = Some(t0.elapsed());
            // A cancelled call: its late answer is discarded, and the next call gets its own.
            let p = calc.call_nonblocking(slow, &50)?;
            calc.cancel(p);
            let p = calc.call_nonblocking(slow, &3)?;
            log.waited.push(calc.wait(p, Duration::from_secs(30)));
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
    let log = Arc::new(Mutex::new(Log::default()));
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
        slow: None,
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
            g.sums.len() == 20 && g.echoes.len() == 20 && g.waited.len() == 3
        };
        if done || Instant::now() > until {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    container.stop().unwrap();
    let g = log.lock().unwrap();
    // Every call answered by the other container's on_request.
    assert_eq!(g.sums, (0..20).map(|i| i + 1000).collect::<Vec<_>>());
    // Every event reached the other container's on_event, which echoed value × 10.
    assert_eq!(g.echoes, (0..20).map(|i| i * 10).collect::<Vec<_>>());
    // Waiting for non-blocking calls: answered; timed out (and not early); after a cancelled
    // call (answered 50 late), the next call's own answer.
    assert_eq!(
        g.waited,
        vec![Ok(42), Err(PortCallError::Timeout), Ok(3)],
        "wait: answered, timed out, after a cancel"
    );
    assert!(
        g.timed_out_after
            .is_some_and(|d| d >= Duration::from_millis(100)),
        "the wait timed out before its timeout: {:?}",
        g.timed_out_after
    );
    assert_eq!(field(&srv.cmd("events"), "events"), 20);
}
