//! CAN: slcan over a byte link, CANopen and the CiA 402 base over pseudo-terminals, against
//! third-party peers (python-can's slcan interface, python-canopen `LocalNode`s) and the Rust
//! drive simulator; the zero-allocation proof of CAN frame I/O; the PREEMPT_RT guest with
//! SocketCAN (opt-in).

use std::io::{BufRead, BufReader, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use cris::can::slcan::{self, MAX_LINE, SlcanMessage};
use cris::can::{CanBus, CanFrame, CanId, SlcanBus, SlcanParser};
use cris::canopen::sdo::{SdoAbortCode, SdoClient, SdoError, SdoProgress};
use cris::canopen::{CanOpenFrame, NodeId, classify};
use cris::cia402::sim::{DriveSim, DriveSimConfig, SimBus, SimServer};
use cris::cia402::{Cia402Base, Cia402Config, Side};
use cris::{BaseIoError, DeviceSpec, Driver, Fault, Link, MobileBase, Timestamp, Twist};
use nix::errno::Errno;
use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};

use super::{allocations_in, python, repo_root};

// ---------------------------------------------------------------------------------------------
// A null-modem cable between two pseudo-terminals: what one end writes, the other reads. Each
// end is a pty slave that a program opens by path (the Rust driver one, a python peer the
// other). A side whose slave nobody has open is absent: bytes towards it are dropped (and
// counted), so a peer that starts later never reads stale traffic.

struct PtyCable {
    a: PathBuf,
    b: PathBuf,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

fn nix_io(e: Errno) -> std::io::Error {
    std::io::Error::from_raw_os_error(e as i32)
}

fn open_end() -> (OwnedFd, PathBuf) {
    let pty = nix::pty::openpty(None, None).map_err(nix_io).unwrap();
    let path = nix::unistd::ttyname(&pty.slave).map_err(nix_io).unwrap();
    cris::serial::configure_raw(&pty.slave, 115_200).unwrap();
    fcntl(&pty.master, FcntlArg::F_SETFL(OFlag::O_NONBLOCK)).unwrap();
    // Closing our slave leaves the end absent until a program opens it.
    drop(pty.slave);
    (pty.master, path)
}

impl PtyCable {
    fn new() -> PtyCable {
        let (ma, a) = open_end();
        let (mb, b) = open_end();
        let stop = Arc::new(AtomicBool::new(false));
        let dropped = Arc::new(AtomicU64::new(0));
        let (s, d) = (Arc::clone(&stop), Arc::clone(&dropped));
        let thread = std::thread::spawn(move || relay(ma, mb, s, d));
        PtyCable {
            a,
            b,
            stop,
            dropped,
            thread: Some(thread),
        }
    }
}

impl Drop for PtyCable {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn relay(ma: OwnedFd, mb: OwnedFd, stop: Arc<AtomicBool>, dropped: Arc<AtomicU64>) {
    let ends = [ma, mb];
    let mut present = [false, false];
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::SeqCst) {
        let mut fds = [
            PollFd::new(ends[0].as_fd(), PollFlags::POLLIN),
            PollFd::new(ends[1].as_fd(), PollFlags::POLLIN),
        ];
        let _ = poll(&mut fds, PollTimeout::from(2u8));
        let mut moved = false;
        for from in 0..2 {
            let to = 1 - from;
            match nix::unistd::read(&ends[from], &mut buf) {
                Ok(n) => {
                    present[from] = true;
                    moved |= n > 0;
                    if !present[to] {
                        dropped.fetch_add(n as u64, Ordering::Relaxed);
                        continue;
                    }
                    let mut sent = 0;
                    let give_up = Instant::now() + Duration::from_millis(100);
                    while sent < n && Instant::now() < give_up {
                        match nix::unistd::write(&ends[to], &buf[sent..n]) {
                            Ok(k) => sent += k,
                            Err(Errno::EAGAIN | Errno::EINTR) => {
                                std::thread::sleep(Duration::from_millis(1))
                            }
                            Err(_) => break,
                        }
                    }
                    dropped.fetch_add((n - sent) as u64, Ordering::Relaxed);
                }
                Err(Errno::EAGAIN | Errno::EINTR) => present[from] = true,
                // EIO: nobody has this end's slave open.
                Err(_) => present[from] = false,
            }
        }
        // An absent end makes poll return at once (hang-up): do not spin.
        let both = present[0] && present[1];
        if !moved && !both {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Python peers.

fn peers_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers")
}

fn skip_without_python(what: &str) -> Option<PathBuf> {
    let py = python();
    if py.is_none() {
        println!(
            "SKIPPED: {what}: no Python found (set OPROS_PY, or create {}/.venv or /work/venv with \
             scripts/requirements.txt)",
            repo_root().display()
        );
    }
    py
}

/// A python peer process speaking line commands on stdin and answering on stdout.
struct PyPeer {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
    stderr: Arc<Mutex<String>>,
    name: String,
}

impl PyPeer {
    fn spawn(py: &Path, script: &str, args: &[&str]) -> PyPeer {
        let mut child = Command::new(py)
            .arg(peers_dir().join(script))
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot run {}: {e}", py.display()));
        let stdin = child.stdin.take().unwrap();
        let (tx, lines) = channel();
        let out = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let stderr = Arc::new(Mutex::new(String::new()));
        let (err, e2) = (child.stderr.take().unwrap(), Arc::clone(&stderr));
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                let mut s = e2.lock().unwrap();
                s.push_str(&l);
                s.push('\n');
            }
        });
        PyPeer {
            child,
            stdin,
            lines,
            stderr,
            name: script.to_owned(),
        }
    }

    /// Waits for a line starting with `prefix`; returns the rest.
    fn expect(&mut self, prefix: &str, limit: Duration) -> String {
        let end = Instant::now() + limit;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    if let Some(rest) = l.strip_prefix(prefix) {
                        return rest.trim().to_owned();
                    }
                }
                Err(_) => panic!(
                    "{}: no `{prefix}` line within {limit:?}; stderr:\n{}",
                    self.name,
                    self.stderr.lock().unwrap()
                ),
            }
        }
    }

    fn send(&mut self, line: &str) {
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
    }

    fn state(&mut self) -> serde_json::Value {
        self.send("state");
        let s = self.expect("STATE ", Duration::from_secs(10));
        serde_json::from_str(&s).unwrap()
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    fn quit(mut self) -> serde_json::Value {
        self.send("quit");
        let s = self.expect("STATE ", Duration::from_secs(10));
        let status = self.child.wait().unwrap();
        assert!(
            status.success(),
            "{} exited with {status}:\n{}",
            self.name,
            self.stderr.lock().unwrap()
        );
        serde_json::from_str(&s).unwrap()
    }
}

impl Drop for PyPeer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn jnum(v: &serde_json::Value, node: u8, key: &str) -> i64 {
    v[node.to_string()][key]
        .as_i64()
        .unwrap_or_else(|| panic!("no {key} of node {node} in {v}"))
}

fn jstr(v: &serde_json::Value, node: u8, key: &str) -> String {
    v[node.to_string()][key].as_str().unwrap_or("").to_owned()
}

// ---------------------------------------------------------------------------------------------
// Driver helpers on the wall clock.

/// Timeouts for a loaded machine and a python peer; the ones under test are set per test.
fn relaxed() -> Cia402Config {
    Cia402Config {
        left_node: 2,
        right_node: 3,
        right_inverted: true,
        heartbeat_period: Duration::from_millis(100),
        heartbeat_timeout: Duration::from_millis(1500),
        sdo_timeout: Duration::from_secs(2),
        enable_timeout: Duration::from_secs(10),
        tpdo_period: Duration::from_millis(50),
        pdo_timeout: Duration::from_secs(3),
        rpdo_deadline: Duration::from_secs(3),
        deadman_timeout: Duration::from_secs(3),
        ..Cia402Config::default()
    }
}

fn open_base(path: &Path, cfg: Cia402Config) -> Cia402Base {
    let spec = match DeviceSpec::parse(&format!(
        "cia402:slcan:{}#left={},right={}",
        path.display(),
        cfg.left_node,
        cfg.right_node
    ))
    .unwrap()
    {
        DeviceSpec::Cia402(s) => s,
        other => panic!("{other}"),
    };
    Cia402Base::open(&spec, cfg, Timestamp::now()).unwrap()
}

fn step(drv: &mut Cia402Base, twist: Option<Twist>) -> Result<(), BaseIoError> {
    let now = Timestamp::now();
    if let Some(t) = twist {
        let _ = drv.set_twist(t, now);
    }
    let r = drv.update(now);
    std::thread::sleep(Duration::from_millis(5));
    r
}

fn run(drv: &mut Cia402Base, dur: Duration, twist: Option<Twist>) -> Result<(), BaseIoError> {
    let end = Instant::now() + dur;
    while Instant::now() < end {
        step(drv, twist)?;
    }
    Ok(())
}

fn run_until(
    drv: &mut Cia402Base,
    limit: Duration,
    twist: Option<Twist>,
    what: &str,
    mut pred: impl FnMut(&mut Cia402Base) -> bool,
) {
    let end = Instant::now() + limit;
    loop {
        if let Err(e) = step(drv, twist) {
            panic!(
                "{what}: update failed: {}",
                drv.fault_report().map_or(e.to_string(), |r| r.to_string())
            );
        }
        if pred(drv) {
            return;
        }
        assert!(Instant::now() < end, "{what}: not reached within {limit:?}");
    }
}

/// Runs until `update` fails; returns the error.
fn run_until_fault(drv: &mut Cia402Base, limit: Duration, twist: Option<Twist>) -> BaseIoError {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if let Err(e) = step(drv, twist) {
            return e;
        }
    }
    panic!("no fault within {limit:?}");
}

/// Reconnects until the base is enabled again (the peer may take a while to come up).
fn recover(drv: &mut Cia402Base, limit: Duration) {
    let end = Instant::now() + limit;
    'outer: while Instant::now() < end {
        drv.reconnect(Timestamp::now()).unwrap();
        loop {
            match step(drv, None) {
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(200));
                    continue 'outer;
                }
                Ok(()) if drv.is_enabled() => return,
                Ok(()) => {}
            }
            if Instant::now() >= end {
                break 'outer;
            }
        }
    }
    panic!(
        "not enabled again within {limit:?}: {:?}",
        drv.fault_report().map(|e| e.to_string())
    );
}

// ---------------------------------------------------------------------------------------------
// Codec vectors of the slcan framing and the CANopen frames (pure; more beside the code).

#[test]
fn slcan_and_canopen_frame_vectors() {
    let mut b = [0u8; MAX_LINE];
    let line = |b: &mut [u8; MAX_LINE], f: &CanFrame| {
        let n = slcan::encode_frame(f, b).unwrap();
        String::from_utf8(b[..n].to_vec()).unwrap()
    };
    let f = CanFrame::new(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
    assert_eq!(line(&mut b, &f), "t1234DEADBEEF\r");
    let e = CanFrame::new(CanId::Extended(0x0ABC_DEF1), &[1, 2, 3]).unwrap();
    assert_eq!(line(&mut b, &e), "T0ABCDEF13010203\r");
    assert_eq!(
        line(
            &mut b,
            &CanFrame::remote(CanId::Standard(0x701), 1).unwrap()
        ),
        "r7011\r"
    );
    assert_eq!(
        line(&mut b, &CanFrame::remote(CanId::Extended(0x10), 0).unwrap()),
        "R000000100\r"
    );
    let n = slcan::encode(&SlcanMessage::SetBitrate(slcan::Bitrate::M1), &mut b).unwrap();
    assert_eq!(&b[..n], b"S8\r");
    let n = slcan::encode(&SlcanMessage::Open, &mut b).unwrap();
    assert_eq!(&b[..n], b"O\r");
    let n = slcan::encode(&SlcanMessage::Close, &mut b).unwrap();
    assert_eq!(&b[..n], b"C\r");
    assert_eq!(slcan::decode(&[0x07]), Ok(SlcanMessage::Error));
    // SDO expedited download of the controlword 0x000F to node 2, its response, an abort.
    let node = NodeId::new(2).unwrap();
    let req = cris::canopen::sdo::encode_download_expedited(node, 0x6040, 0, &[0x0F, 0]).unwrap();
    assert_eq!(line(&mut b, &req), "t60282B4060000F000000\r");
    let resp = cris::canopen::sdo::encode_download_response(node, 0x6040, 0);
    assert_eq!(line(&mut b, &resp), "t58286040600000000000\r");
    let up = cris::canopen::sdo::encode_upload_initiated(node, 0x1008, 0, 27);
    assert_eq!(line(&mut b, &up), "t5828410810001B000000\r");
    let abort = cris::canopen::sdo::encode_server_abort(node, 0x5555, 0, SdoAbortCode::NO_OBJECT);
    assert_eq!(line(&mut b, &abort), "t58288055550000000206\r");
    // RPDO1 of node 2: controlword 0x000F, target velocity +17387 increments/s.
    let m = cris::canopen::PdoMapping::new(&[
        cris::canopen::PdoEntry::new(0x6040, 0, 16),
        cris::canopen::PdoEntry::new(0x60FF, 0, 32),
    ])
    .unwrap();
    let pdo = m.pack(0x202, &[0x000F, 17_387]);
    assert_eq!(line(&mut b, &pdo), "t20260F00EB430000\r");
    assert_eq!(classify(&pdo), CanOpenFrame::Rpdo(1, node));
    // The CiA 402 enable sequence.
    let mut d = cris::cia402::DeviceStateMachine::new();
    d.boot();
    let mut seq = Vec::new();
    let mut last = 0;
    while d.state() != cris::cia402::State::OperationEnabled {
        let cw = cris::cia402::enable_controlword(d.state(), last);
        seq.push(cw);
        d.on_controlword(cw);
        last = cw;
    }
    assert_eq!(seq, [0x0006, 0x0007, 0x000F]);
}

// ---------------------------------------------------------------------------------------------
// The slcan codec against python-can's slcan interface.

fn frame_text(f: &CanFrame) -> String {
    let data = if f.is_remote() || f.data().is_empty() {
        "-".to_owned()
    } else {
        f.data().iter().map(|b| format!("{b:02X}")).collect()
    };
    format!(
        "{:X} {} {} {} {data}",
        f.raw_id(),
        u8::from(f.id().is_extended()),
        u8::from(f.is_remote()),
        f.dlc()
    )
}

fn recv_frames(bus: &mut dyn CanBus, n: usize, limit: Duration) -> Vec<CanFrame> {
    let end = Instant::now() + limit;
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < end {
        match bus.recv().unwrap() {
            Some(f) => got.push(f),
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    got
}

#[test]
fn python_can_slcan_interoperates_with_the_rust_codec() {
    let Some(py) = skip_without_python("python-can slcan cross-check") else {
        return;
    };
    let cable = PtyCable::new();
    let link = Link::Slcan {
        path: cable.a.clone(),
        baud: 115_200,
    };
    let mut bus = SlcanBus::open(&link, 1_000_000).unwrap();
    let b = cable.b.display().to_string();
    let mut peer = PyPeer::spawn(&py, "slcan_echo.py", &[&b]);
    peer.expect("READY", Duration::from_secs(30));
    // What python-can sent.
    let expected = [
        CanFrame::standard(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
        CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[0, 1, 2, 3, 4, 5, 6, 7]).unwrap(),
        CanFrame::remote(CanId::Standard(0x7FF), 2).unwrap(),
        CanFrame::standard(0x000, &[]).unwrap(),
        CanFrame::remote(CanId::Extended(0x1FFF_FFFF), 0).unwrap(),
    ];
    let got = recv_frames(&mut bus, expected.len(), Duration::from_secs(10));
    assert_eq!(got, expected);
    // What the Rust codec sends, python-can decodes; its echoes (id + 1) come back.
    let mine = [
        CanFrame::standard(0x0, &[0x11]).unwrap(),
        CanFrame::standard(0x7FE, &[0xFF; 8]).unwrap(),
        CanFrame::new(CanId::Extended(0x0000_0100), &[]).unwrap(),
        CanFrame::remote(CanId::Standard(0x701), 1).unwrap(),
        CanFrame::remote(CanId::Extended(0x1234_5678), 8).unwrap(),
    ];
    for f in &mine {
        assert!(bus.send(f).unwrap());
    }
    for f in &mine {
        assert_eq!(peer.expect("RX ", Duration::from_secs(10)), frame_text(f));
    }
    let echoes = recv_frames(&mut bus, mine.len(), Duration::from_secs(10));
    let want: Vec<CanFrame> = mine
        .iter()
        .map(|f| {
            let id = match f.id() {
                CanId::Standard(v) => CanId::Standard(v + 1),
                CanId::Extended(v) => CanId::Extended(v + 1),
            };
            if f.is_remote() {
                CanFrame::remote(id, f.dlc()).unwrap()
            } else {
                CanFrame::new(id, f.data()).unwrap()
            }
        })
        .collect();
    assert_eq!(echoes, want);
    peer.send("quit");
    peer.expect("BYE", Duration::from_secs(10));
    let s = bus.stats();
    // python-can's own open sequence (C, S8, an empty line, O, O) and close (C) arrive as
    // other messages; nothing was malformed.
    assert!(s.other_messages >= 4, "{s}");
    assert_eq!(
        (s.malformed, s.truncated, s.garbage_bytes),
        (0, 0, 0),
        "{s}"
    );
    println!("python-can slcan cross-check: {s}");
}

// ---------------------------------------------------------------------------------------------
// The SDO client against python-canopen's SDO server.

fn sdo_transfer(
    bus: &mut dyn CanBus,
    c: &mut SdoClient,
    first: CanFrame,
) -> Result<Vec<u8>, SdoError> {
    assert!(bus.send(&first).unwrap());
    loop {
        bus.flush().unwrap();
        match bus.recv().unwrap() {
            Some(f) if classify(&f) == CanOpenFrame::SdoResponse(c.node()) => {
                match c.on_response(&f, Timestamp::now()) {
                    SdoProgress::Send(n) => assert!(bus.send(&n).unwrap()),
                    SdoProgress::Done => return Ok(c.data().to_vec()),
                    SdoProgress::Failed { error, abort } => {
                        if let Some(a) = abort {
                            bus.send(&a).unwrap();
                        }
                        return Err(error);
                    }
                    SdoProgress::Ignored => {}
                }
            }
            Some(_) => {}
            None => {
                if let Some(SdoProgress::Failed { error, .. }) = c.poll(Timestamp::now()) {
                    return Err(error);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

#[test]
fn python_canopen_sdo_server_answers_expedited_and_segmented_transfers() {
    let Some(py) = skip_without_python("python-canopen SDO cross-check") else {
        return;
    };
    let cable = PtyCable::new();
    let link = Link::Slcan {
        path: cable.a.clone(),
        baud: 115_200,
    };
    let mut bus = SlcanBus::open(&link, 1_000_000).unwrap();
    let b = cable.b.display().to_string();
    let mut peer = PyPeer::spawn(&py, "cia402_peer.py", &[&b]);
    peer.expect("READY", Duration::from_secs(30));
    let node = NodeId::new(2).unwrap();
    let mut c = SdoClient::new(node, Duration::from_secs(2));
    // Expedited upload: the device type.
    let f = c.upload(0x1000, 0, Timestamp::now()).unwrap();
    assert_eq!(
        sdo_transfer(&mut bus, &mut c, f).unwrap(),
        0x0002_0192u32.to_le_bytes()
    );
    // Segmented upload: the device name (27 bytes, four segments).
    let f = c.upload(0x1008, 0, Timestamp::now()).unwrap();
    assert_eq!(
        sdo_transfer(&mut bus, &mut c, f).unwrap(),
        b"python-canopen CiA 402 peer"
    );
    // Segmented download, read back by SDO and reported by the peer.
    let label = b"left wheel drive, gear 20:1, 4096 cpr";
    let f = c.download(0x2000, 0, label, Timestamp::now()).unwrap();
    sdo_transfer(&mut bus, &mut c, f).unwrap();
    let f = c.upload(0x2000, 0, Timestamp::now()).unwrap();
    assert_eq!(sdo_transfer(&mut bus, &mut c, f).unwrap(), label);
    assert_eq!(
        jstr(&peer.state(), 2, "label"),
        String::from_utf8_lossy(label)
    );
    // Expedited download of 1, 2 and 4 bytes.
    for (index, data) in [
        (0x6060u16, vec![3u8]),
        (0x1017, vec![0, 0]),
        (0x60FF, vec![0, 0, 0, 0]),
    ] {
        let f = c.download(index, 0, &data, Timestamp::now()).unwrap();
        sdo_transfer(&mut bus, &mut c, f).unwrap();
    }
    assert_eq!(jnum(&peer.state(), 2, "mode"), 3);
    // Aborts, named.
    for (index, sub, write, code) in [
        (0x5555u16, 0u8, None, SdoAbortCode::NO_OBJECT),
        (0x1018, 9, None, SdoAbortCode::NO_SUBINDEX),
        (0x6041, 0, Some(vec![0u8, 0]), SdoAbortCode::READ_ONLY),
        (0x6040, 0, Some(vec![6]), SdoAbortCode::LENGTH_MISMATCH),
        (
            0x1A00,
            1,
            Some(0x1008_0020u32.to_le_bytes().to_vec()),
            SdoAbortCode::NOT_MAPPABLE,
        ),
    ] {
        let f = match &write {
            None => c.upload(index, sub, Timestamp::now()).unwrap(),
            Some(d) => c.download(index, sub, d, Timestamp::now()).unwrap(),
        };
        let e = sdo_transfer(&mut bus, &mut c, f).unwrap_err();
        assert_eq!(e, SdoError::Abort { index, sub, code }, "{e}");
    }
    let e = SdoError::Abort {
        index: 0x5555,
        sub: 0,
        code: SdoAbortCode::NO_OBJECT,
    };
    assert_eq!(
        e.to_string(),
        "SDO 0x5555:00 aborted by the node: 0x06020000 (object does not exist in the object dictionary)"
    );
    // A node that does not exist: timeout.
    let mut nobody = SdoClient::new(NodeId::new(99).unwrap(), Duration::from_millis(300));
    let f = nobody.upload(0x1000, 0, Timestamp::now()).unwrap();
    assert_eq!(
        sdo_transfer(&mut bus, &mut nobody, f),
        Err(SdoError::Timeout {
            index: 0x1000,
            sub: 0
        })
    );
    peer.quit();
    let s = bus.stats();
    assert_eq!((s.malformed, s.truncated), (0, 0), "{s}");
}

// ---------------------------------------------------------------------------------------------
// The CiA 402 base against two python-canopen LocalNodes.

#[test]
fn python_canopen_drives_enable_move_stop_fault_and_recover() {
    let Some(py) = skip_without_python("CiA 402 base against python-canopen drives") else {
        return;
    };
    let cable = PtyCable::new();
    let b = cable.b.display().to_string();
    // The left drive starts near the top of the 32-bit range: it wraps while driving.
    let positions = format!("{},{}", i32::MAX - 20_000, -5_000);
    let mut peer = PyPeer::spawn(&py, "cia402_peer.py", &[&b, "--positions", &positions]);
    let ready: serde_json::Value =
        serde_json::from_str(&peer.expect("READY ", Duration::from_secs(30))).unwrap();
    let (p0l, p0r) = (jnum(&ready, 2, "position"), jnum(&ready, 3, "position"));
    let cfg = Cia402Config {
        deadman_timeout: Duration::from_millis(400),
        ..relaxed()
    };
    let k = cfg.metres_per_count();
    let wheel_base = cfg.wheel_base;
    let mut drv = open_base(&cable.a, cfg);

    // Bring-up: both LocalNodes reach Operation enabled.
    let t0 = Instant::now();
    run_until(&mut drv, Duration::from_secs(30), None, "enable", |d| {
        d.is_enabled()
    });
    println!("python peers: enabled after {:?}", t0.elapsed());
    for side in [Side::Left, Side::Right] {
        assert_eq!(drv.drive(side).name(), Some("python-canopen CiA 402 peer"));
        assert_eq!(drv.drive(side).device_type, Some(0x0002_0192));
    }
    let s = peer.state();
    for node in [2u8, 3] {
        assert_eq!(jnum(&s, node, "nmt"), 5, "Operational: {s}");
        assert_eq!(jstr(&s, node, "state"), "Operation enabled");
        assert_eq!(jnum(&s, node, "mode"), 3);
        assert_eq!(jnum(&s, node, "heartbeat_ms"), 100);
        assert_eq!(jnum(&s, node, "controlword"), 0x0F);
        assert_eq!(jnum(&s, node, "rpdo1_cob"), 0x200 + i64::from(node));
        assert_eq!(
            s[node.to_string()]["tpdo1_map"],
            serde_json::json!([0x6041_0010u32, 0x6064_0020u32])
        );
    }

    // A twist: straight, then an arc; then stop.
    run(
        &mut drv,
        Duration::from_millis(1500),
        Some(Twist::new(0.2, 0.0)),
    )
    .unwrap();
    let s = peer.state();
    let v = (0.2 / k).round() as i64;
    assert_eq!(jnum(&s, 2, "target"), v);
    assert_eq!(jnum(&s, 3, "target"), -v, "the right drive is inverted");
    run(
        &mut drv,
        Duration::from_millis(1000),
        Some(Twist::new(0.1, 0.5)),
    )
    .unwrap();
    run_until(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::ZERO),
        "stop",
        |d| d.drive(Side::Left).velocity == 0 && d.drive(Side::Right).velocity == 0,
    );
    run(&mut drv, Duration::from_millis(400), Some(Twist::ZERO)).unwrap();
    let s = peer.state();
    let (pl, pr) = (jnum(&s, 2, "position"), jnum(&s, 3, "position"));
    assert!(pl < 0, "the left position wrapped past i32::MAX: {pl}");
    let wrap = |a: i64, b: i64| f64::from((a as i32).wrapping_sub(b as i32));
    let (peer_l, peer_r) = (wrap(pl, p0l) * k, -wrap(pr, p0r) * k);
    let (tl, tr) = drv.wheel_travel();
    assert!(
        (tl - peer_l).abs() < 1e-9 && (tr - peer_r).abs() < 1e-9,
        "driver travel ({tl}, {tr}) m vs the peers' integrated positions ({peer_l}, {peer_r}) m"
    );
    let pose = drv.odometry().pose;
    let theta = cris::types::normalize_angle((tr - tl) / wheel_base);
    assert!((pose.theta - theta).abs() < 1e-9, "{pose:?} vs θ {theta}");
    assert!(pose.x > 0.3 && pose.y > 0.0, "{pose:?}");
    assert!((drv.drive(Side::Left).position.unwrap() as i64 - pl).abs() == 0);
    println!(
        "python peers: positions L {pl} R {pr}; travel L {tl:.4} m R {tr:.4} m; pose x {:.4} y {:.4} θ {:.4}",
        pose.x, pose.y, pose.theta
    );

    // Deadman: commands stop, the driver zeroes the targets itself.
    run(
        &mut drv,
        Duration::from_millis(300),
        Some(Twist::new(0.1, 0.0)),
    )
    .unwrap();
    let last_command = Instant::now();
    assert_ne!(jnum(&peer.state(), 2, "target"), 0);
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        step(&mut drv, None).unwrap();
        if jnum(&peer.state(), 2, "target") == 0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the deadman did not stop the wheels"
        );
    }
    assert!(last_command.elapsed() >= Duration::from_millis(400));
    let s = peer.state();
    assert_eq!((jnum(&s, 3, "target"), jnum(&s, 2, "velocity")), (0, 0));
    assert_eq!(jstr(&s, 2, "state"), "Operation enabled", "still enabled");
    assert_eq!(drv.link_stats().deadman_stops, 1);

    // A drive fault (EMCY 0x2310): a safety stop; reconnect resets it.
    peer.send("fault 2 0x2310");
    peer.expect("OK", Duration::from_secs(5));
    let e = run_until_fault(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::new(0.1, 0.0)),
    );
    assert_eq!(
        e,
        BaseIoError::DriveFault {
            node: 2,
            code: 0x2310
        }
    );
    assert_eq!(e.fault(), Fault::SafetyStop);
    assert_eq!(
        jnum(&peer.state(), 3, "target"),
        0,
        "the other wheel stopped"
    );
    recover(&mut drv, Duration::from_secs(30));
    let s = peer.state();
    assert_eq!(jstr(&s, 2, "state"), "Operation enabled");
    assert_eq!(jnum(&s, 2, "error_code"), 0);
    assert!(drv.can_stats().fault_resets >= 1);

    // The peer dies: heartbeat lost, a lost link.
    peer.kill();
    let e = run_until_fault(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::new(0.1, 0.0)),
    );
    assert!(
        matches!(e, BaseIoError::HeartbeatLost { .. }),
        "{}",
        drv.fault_report().unwrap()
    );
    assert_eq!(drv.fault(), Some(Fault::LinkLost));
    println!("python peers: {}", drv.fault_report().unwrap());

    // A new peer comes up: the driver recovers.
    let mut peer = PyPeer::spawn(&py, "cia402_peer.py", &[&b]);
    peer.expect("READY", Duration::from_secs(30));
    recover(&mut drv, Duration::from_secs(40));
    run(
        &mut drv,
        Duration::from_millis(500),
        Some(Twist::new(0.1, 0.0)),
    )
    .unwrap();
    let s = peer.state();
    assert_eq!(jnum(&s, 2, "target"), (0.1 / k).round() as i64);
    assert!(jnum(&s, 2, "position") > 0, "the new drive moves: {s}");

    // Shutdown releases the drives.
    drv.shutdown().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let s = peer.quit();
    for node in [2u8, 3] {
        assert_eq!(jstr(&s, node, "state"), "Ready to switch on");
        assert_eq!(jnum(&s, node, "nmt"), 127, "Pre-operational");
        assert_eq!(jnum(&s, node, "target"), 0);
    }
    let l = drv.link_stats();
    let c = drv.can_stats();
    assert_eq!((l.malformed, l.truncated), (0, 0), "{l}");
    assert!(l.reconnects >= 2, "{l}");
    println!("python peers: {l}");
    println!("python peers: CANopen {c}");
    println!(
        "python peers: cable dropped {} bytes while an end was absent",
        cable.dropped.load(Ordering::Relaxed)
    );
}

// ---------------------------------------------------------------------------------------------
// The CiA 402 base against the Rust drive simulator over slcan on a pty (no python needed).

fn sim_drives(left: u8, right: u8) -> Vec<DriveSim> {
    [left, right]
        .into_iter()
        .map(|node| {
            DriveSim::new(&DriveSimConfig {
                node,
                ..DriveSimConfig::default()
            })
            .unwrap()
        })
        .collect()
}

#[test]
fn rust_simulator_over_slcan_enables_drives_and_reports_faults() {
    let server = SimServer::spawn_pty(sim_drives(2, 3), None).unwrap();
    let path = server.path().unwrap().to_owned();
    let mut drv = open_base(&path, relaxed());
    run_until(&mut drv, Duration::from_secs(20), None, "enable", |d| {
        d.is_enabled()
    });
    assert_eq!(
        drv.drive(Side::Right).name(),
        Some("opros simulated CiA 402 drive")
    );
    run(
        &mut drv,
        Duration::from_millis(800),
        Some(Twist::new(0.25, 0.0)),
    )
    .unwrap();
    run_until(
        &mut drv,
        Duration::from_secs(10),
        Some(Twist::ZERO),
        "stop",
        |d| d.drive(Side::Left).velocity == 0 && d.drive(Side::Right).velocity == 0,
    );
    run(&mut drv, Duration::from_millis(200), Some(Twist::ZERO)).unwrap();
    let k = drv.config().metres_per_count();
    let l = server.snapshot(2).unwrap();
    let r = server.snapshot(3).unwrap();
    let (tl, tr) = drv.wheel_travel();
    assert!(
        (tl - f64::from(l.position) * k).abs() < 1e-9,
        "{tl} vs {l:?}"
    );
    assert!(
        (tr + f64::from(r.position) * k).abs() < 1e-9,
        "{tr} vs {r:?}"
    );
    assert!(tl > 0.1, "{tl}");
    server.inject_fault(3, 0x4310);
    let e = run_until_fault(&mut drv, Duration::from_secs(10), None);
    assert_eq!(
        e,
        BaseIoError::DriveFault {
            node: 3,
            code: 0x4310
        }
    );
    assert_eq!(
        drv.fault_report().unwrap().to_string(),
        format!(
            "slcan:{}@115200: safety stop: node 3: drive fault, EMCY 0x4310 (excess temperature of the drive)",
            path.display()
        )
    );
    recover(&mut drv, Duration::from_secs(20));
    drv.shutdown().unwrap();
    let s = drv.link_stats();
    assert_eq!(
        (s.malformed, s.truncated, s.garbage_bytes),
        (0, 0, 0),
        "{s}"
    );
    assert_eq!(drv.bus_stats().adapter_errors, 0);
}

// ---------------------------------------------------------------------------------------------
// Zero allocation in steady state.

#[test]
fn can_frame_io_does_not_allocate_per_frame() {
    // 1. The codec and the parser.
    let frames: Vec<CanFrame> = (0..64u16)
        .map(|i| CanFrame::standard(0x180 + i, &i.to_le_bytes()).unwrap())
        .collect();
    let mut parser = SlcanParser::new();
    let mut line = [0u8; MAX_LINE];
    let mut parse_round = |parser: &mut SlcanParser| {
        let mut n_ok = 0;
        for f in &frames {
            let n = slcan::encode_frame(f, &mut line).unwrap();
            parser.push(&line[..n]);
            while let Some(m) = parser.next_message() {
                if matches!(m, SlcanMessage::Frame { .. }) {
                    n_ok += 1;
                }
            }
        }
        n_ok
    };
    parse_round(&mut parser);
    let (n, allocs) = allocations_in(|| (0..200).map(|_| parse_round(&mut parser)).sum::<usize>());
    assert_eq!(n, 200 * frames.len());
    assert_eq!(allocs, 0, "{allocs} allocations over {n} slcan frames");

    // 2. SDO transfers (expedited and segmented) against a simulated drive in memory.
    let t = Timestamp::from_millis(1);
    let mut bus = SimBus::new(sim_drives(2, 3), t, "sim");
    while bus.recv().unwrap().is_some() {}
    let node = NodeId::new(2).unwrap();
    let mut c = SdoClient::new(node, Duration::from_secs(1));
    let sdo_round = |bus: &mut SimBus, c: &mut SdoClient| {
        let mut done = 0;
        for step in 0..3 {
            let first = match step {
                0 => c.upload(0x1008, 0, t),
                1 => c.download(0x2000, 0, b"a label of 20 bytes!", t),
                _ => c.upload(0x6041, 0, t),
            }
            .unwrap();
            bus.send(&first).unwrap();
            while let Some(f) = bus.recv().unwrap() {
                match c.on_response(&f, t) {
                    SdoProgress::Send(n) => {
                        bus.send(&n).unwrap();
                    }
                    SdoProgress::Done => done += 1,
                    SdoProgress::Failed { error, .. } => panic!("{error}"),
                    SdoProgress::Ignored => {}
                }
            }
        }
        done
    };
    sdo_round(&mut bus, &mut c);
    let (done, allocs) =
        allocations_in(|| (0..300).map(|_| sdo_round(&mut bus, &mut c)).sum::<usize>());
    assert_eq!(done, 900);
    assert_eq!(allocs, 0, "{allocs} allocations over {done} SDO transfers");

    // 3. The whole driver in steady state (RPDOs out; TPDOs, heartbeats in) over slcan on a pty,
    //    the simulated drives on their own thread.
    let server = SimServer::spawn_pty(sim_drives(2, 3), None).unwrap();
    let path = server.path().unwrap().to_owned();
    let cfg = Cia402Config {
        tpdo_period: Duration::from_millis(2),
        ..relaxed()
    };
    let mut drv = open_base(&path, cfg);
    run_until(&mut drv, Duration::from_secs(20), None, "enable", |d| {
        d.is_enabled()
    });
    let twist = Twist::new(0.2, 0.1);
    run(&mut drv, Duration::from_millis(300), Some(twist)).unwrap();
    let start = drv.link_stats().frames_ok;
    let (result, allocs) = allocations_in(|| {
        let deadline = Instant::now() + Duration::from_secs(120);
        let mut cycles = 0u64;
        while drv.link_stats().frames_ok < start + 3000 && Instant::now() < deadline {
            let now = Timestamp::now();
            drv.set_twist(twist, now)
                .map_err(|_| BaseIoError::ArmTimeout)?;
            drv.update(now)?;
            std::hint::black_box((drv.odometry(), drv.wheel_speeds(), drv.drive(Side::Left)));
            cycles += 1;
            std::thread::sleep(Duration::from_micros(500));
        }
        Ok::<u64, BaseIoError>(cycles)
    });
    let cycles = result.unwrap();
    let frames = drv.link_stats().frames_ok - start;
    assert!(frames >= 3000, "{frames} frames in {cycles} cycles");
    assert_eq!(
        allocs, 0,
        "{allocs} allocations over {frames} CAN frames in {cycles} cycles"
    );
    assert!(drv.can_stats().rpdos_sent > 10);
}

// ---------------------------------------------------------------------------------------------
// SocketCAN for real: the PREEMPT_RT guest (opt-in, it boots a VM).

#[test]
fn rt_guest_runs_the_cia402_base_over_socketcan_on_preempt_rt() {
    if std::env::var_os("OPROS_RT_GUEST").is_none_or(|v| v != "1") {
        println!(
            "SKIPPED: set OPROS_RT_GUEST=1 to boot the PREEMPT_RT guest with vcan \
             (scripts/rt-guest.sh: qemu, Debian's RT kernel; about 20 s once cached)"
        );
        return;
    }
    let out = Command::new(repo_root().join("scripts/rt-guest.sh"))
        .arg("--binary")
        .arg(env!("CARGO_BIN_EXE_socketcan-selftest"))
        .output()
        .expect("run scripts/rt-guest.sh");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let selftest: Vec<&str> = stdout
        .lines()
        .filter_map(|l| l.find("SELFTEST ").map(|i| &l[i..]))
        .collect();
    for l in &selftest {
        println!("{l}");
    }
    assert!(
        out.status.success(),
        "rt-guest.sh: {}\n{stdout}\n{stderr}",
        out.status
    );
    let has = |p: &str| selftest.iter().any(|l| l.starts_with(p));
    assert!(
        has("SELFTEST kernel: ok: uname -v: #1 SMP PREEMPT_RT"),
        "{stdout}"
    );
    assert!(has("SELFTEST vcan: ok"), "{stdout}");
    assert!(has("SELFTEST cia402-socketcan: ok: enabled"), "{stdout}");
    assert!(has("SELFTEST cyclictest: ok"), "{stdout}");
    assert!(has("SELFTEST done: 0 failed"), "{stdout}");
    assert!(stdout.contains("OPROS-RT-GUEST-EXIT=0"), "{stdout}");
}
