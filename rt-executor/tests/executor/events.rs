//! Events: delivered at once, never concurrently with the component's cycle, none lost; and
//! ports opened with the wrong type.

use std::collections::{HashMap, VecDeque};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rt_executor::port::{
    PortCounters, PortDecl, PortOpenError, PortProvider, PortReceiveError, PortSendError,
    RawClient, RawLoan, RawPublisher, RawSample, RawServer, RawSubscriber, ServiceDecl, Wake,
};
use rt_executor::{
    Component, ComponentResult, ComponentSpec, Context, Event, ExecutionMode, State,
};

use crate::common::*;

// ------------------------------------------------------------------------------------------
// Events: delivered at once, never concurrently with the component's cycle, none lost
// ------------------------------------------------------------------------------------------

/// An in-memory transport for this test binary: queues guarded by mutexes, each send delivered
/// synchronously and the subscriber's wake called on the sender's thread (standing in for the
/// port service thread). It exercises the engine's side of the seam; the real transports are
/// tested in `shm-ports`.
#[derive(Default)]
struct MemTransport {
    inputs: Mutex<HashMap<String, Arc<MemQueue>>>,
    routes: Mutex<HashMap<String, Vec<String>>>,
}

#[derive(Default)]
struct MemQueue {
    q: Mutex<VecDeque<Box<[u64]>>>,
    wake: Mutex<Option<Wake>>,
}

impl MemTransport {
    fn connect(&self, from: &str, to: &str) {
        self.routes
            .lock()
            .unwrap()
            .entry(from.to_string())
            .or_default()
            .push(to.to_string());
    }
}

struct MemPub {
    to: Vec<Arc<MemQueue>>,
    counters: Arc<PortCounters>,
    loans: HashMap<u64, Box<[u64]>>,
    next: u64,
}

impl RawPublisher for MemPub {
    fn loan(&mut self, len: usize) -> Result<RawLoan, PortSendError> {
        let mut buf = vec![0u64; len.max(1)].into_boxed_slice();
        let ptr = NonNull::new(buf.as_mut_ptr().cast::<u8>()).unwrap();
        self.next += 1;
        let bytes = buf.len() * 8;
        self.loans.insert(self.next, buf);
        Ok(RawLoan {
            ptr,
            bytes,
            len,
            handle: self.next,
        })
    }
    fn send(&mut self, loan: RawLoan, _len: usize) -> Result<(), PortSendError> {
        let buf = self.loans.remove(&loan.handle).unwrap();
        for q in &self.to {
            q.q.lock().unwrap().push_back(buf.clone());
            let w = q.wake.lock().unwrap().clone();
            if let Some(w) = w {
                w.wake();
            }
        }
        PortCounters::bump(&self.counters.sent);
        Ok(())
    }
    fn discard(&mut self, loan: RawLoan) {
        self.loans.remove(&loan.handle);
    }
    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}

struct MemSub {
    q: Arc<MemQueue>,
    held: HashMap<u64, Box<[u64]>>,
    next: u64,
    counters: Arc<PortCounters>,
}

impl RawSubscriber for MemSub {
    fn receive(&mut self) -> Result<Option<RawSample>, PortReceiveError> {
        let Some(buf) = self.q.q.lock().unwrap().pop_front() else {
            return Ok(None);
        };
        self.next += 1;
        let s = RawSample {
            ptr: NonNull::new(buf.as_ptr() as *mut u8).unwrap(),
            bytes: buf.len() * 8,
            handle: self.next,
        };
        self.held.insert(self.next, buf);
        PortCounters::bump(&self.counters.received);
        Ok(Some(s))
    }
    fn release(&mut self, sample: RawSample) {
        self.held.remove(&sample.handle);
    }
    fn counters(&self) -> &Arc<PortCounters> {
        &self.counters
    }
}

impl PortProvider for MemTransport {
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
        let key = format!("{component}.{}", decl.name);
        let targets = self
            .routes
            .lock()
            .unwrap()
            .get(&key)
            .cloned()
            .unwrap_or_default();
        let mut inputs = self.inputs.lock().unwrap();
        let to = targets
            .iter()
            .map(|t| inputs.entry(t.clone()).or_default().clone())
            .collect();
        Ok(Box::new(MemPub {
            to,
            counters: Arc::default(),
            loans: HashMap::new(),
            next: 0,
        }))
    }
    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
        let key = format!("{component}.{}", decl.name);
        let q = self.inputs.lock().unwrap().entry(key).or_default().clone();
        *q.wake.lock().unwrap() = wake;
        Ok(Box::new(MemSub {
            q,
            held: HashMap::new(),
            next: 0,
            counters: Arc::default(),
        }))
    }
    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        _wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError> {
        Err(PortOpenError::Transport {
            component: component.to_string(),
            port: decl.name.clone(),
            message: "the in-memory test transport has no services".into(),
        })
    }
    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError> {
        Err(PortOpenError::Transport {
            component: component.to_string(),
            port: decl.name.clone(),
            message: "the in-memory test transport has no services".into(),
        })
    }
}

struct Sender {
    out: Option<rt_executor::port::OutputPort<u64>>,
}
impl Component for Sender {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        self.out = Some(ctx.event_output::<u64>("ev").open()?);
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        Ok(())
    }
}

#[derive(Default)]
struct ReceiverState {
    inside: AtomicBool,
    overlaps: AtomicU64,
    events: Mutex<Vec<u64>>,
    executes: AtomicU64,
}

struct Receiver(Arc<ReceiverState>);
impl Receiver {
    fn enter(&self) {
        if self.0.inside.swap(true, Ordering::AcqRel) {
            self.0.overlaps.fetch_add(1, Ordering::Relaxed);
        }
    }
    fn leave(&self) {
        self.0.inside.store(false, Ordering::Release);
    }
}
impl Component for Receiver {
    fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
        ctx.event_input::<u64>("ev").open()?;
        Ok(())
    }
    fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
        self.enter();
        self.0.executes.fetch_add(1, Ordering::Relaxed);
        std::hint::black_box((0..2_000u64).sum::<u64>());
        self.leave();
        Ok(())
    }
    fn on_event(&mut self, _: &mut Context, event: &Event<'_>) -> ComponentResult {
        self.enter();
        let v = *event.get::<u64>()?;
        assert_eq!(event.port(), "ev");
        self.0.events.lock().unwrap().push(v);
        self.leave();
        Ok(())
    }
}

#[test]
fn events_reach_on_event_at_once_never_concurrently_and_none_is_lost() {
    let _serial = serial();
    let transport = Arc::new(MemTransport::default());
    transport.connect("tx.ev", "rx.ev");
    let st = Arc::new(ReceiverState::default());
    let mut c = container();
    c.set_port_provider(transport.clone());
    c.add(
        ComponentSpec::new("tx", ExecutionMode::Passive),
        Box::new(Sender { out: None }),
    )
    .unwrap();
    c.add(
        ComponentSpec::new("rx", periodic(200, 10)),
        Box::new(Receiver(st.clone())),
    )
    .unwrap();
    c.initialize().unwrap();
    c.start().unwrap();
    // Send from another thread while the receiver's executor runs its cycles.
    const N: u64 = 20_000;
    // The sender's port is held by its component; send through a context-less output opened here.
    let mut out = {
        let mut ctx = Context::new("tx");
        let _ = &mut ctx;
        let decl = PortDecl {
            name: "ev".into(),
            kind: rt_executor::port::PortKind::Event,
            direction: rt_executor::port::PortDirection::Output,
            payload: <u64 as rt_executor::PortPayload>::payload_type(),
            policy: Default::default(),
            max_len: 1,
        };
        transport.open_publisher("tx", &decl).unwrap()
    };
    // Let the receiver's cycles begin, then interleave sends with them.
    assert!(wait_until(Duration::from_secs(10), || st
        .executes
        .load(Ordering::Relaxed)
        > 0));
    for i in 0..N {
        let loan = out.loan(1).unwrap();
        // SAFETY: the loan holds one u64.
        unsafe { loan.ptr.cast::<u64>().as_ptr().write(i) };
        out.send(loan, 1).unwrap();
        if i % 16 == 0 {
            std::thread::sleep(Duration::from_micros(20));
        }
    }
    assert!(wait_until(
        Duration::from_secs(10),
        || st.events.lock().unwrap().len() as u64 == N
    ));
    c.stop().unwrap();
    assert_eq!(
        st.overlaps.load(Ordering::Relaxed),
        0,
        "on_event overlapped on_execute"
    );
    let ev = st.events.lock().unwrap().clone();
    assert_eq!(ev, (0..N).collect::<Vec<_>>(), "events lost or reordered");
    let r = c.report();
    let rx = r.components.iter().find(|x| x.name == "rx").unwrap();
    assert_eq!(rx.counters.events, N);
    assert_eq!(rx.counters.events_dropped, 0);
}

#[test]
fn opening_a_port_with_the_wrong_type_names_both_types() {
    let transport = Arc::new(MemTransport::default());
    let mut c = container();
    c.set_port_provider(transport);
    struct Wrong;
    impl Component for Wrong {
        fn on_initialize(&mut self, ctx: &mut Context) -> ComponentResult {
            ctx.data_output::<f64>("out").open()?;
            Ok(())
        }
        fn on_execute(&mut self, _: &mut Context) -> ComponentResult {
            Ok(())
        }
    }
    let ports = rt_executor::port::PortDecls {
        ports: vec![PortDecl {
            name: "out".into(),
            kind: rt_executor::port::PortKind::Data,
            direction: rt_executor::port::PortDirection::Output,
            payload: <i32 as rt_executor::PortPayload>::payload_type(),
            policy: Default::default(),
            max_len: 1,
        }],
        services: vec![],
    };
    c.add(
        ComponentSpec::new("w", ExecutionMode::Passive).with_ports(ports),
        Box::new(Wrong),
    )
    .unwrap();
    let err = c.initialize().unwrap_err().to_string();
    assert!(
        err.contains("'out'") && err.contains("i32") && err.contains("f64"),
        "{err}"
    );
    assert_eq!(c.state("w"), Some(State::Error));
}
