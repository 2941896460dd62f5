//! The Kobuki driver against the emulator behind a pseudo-terminal, on the wall clock: the
//! same driver a robot at the end of a USB cable gets, the probe's outcomes, and the
//! zero-allocation proof of its frame I/O.

use std::time::{Duration, Instant};

use cris::kobuki::{Kobuki, KobukiConfig, KobukiProbeError, probe};
use cris::{BaseIoError, Driver, MobileBase, Timestamp, Twist};
use cris_sim::kobuki::{KobukiEmulatorConfig, PtyKobuki};
use test_kit::alloc::allocations_in;

fn step(drv: &mut Kobuki, twist: Option<Twist>) -> Result<(), BaseIoError> {
    let now = Timestamp::now();
    if let Some(t) = twist {
        let _ = drv.set_twist(t, now);
    }
    let r = drv.update(now);
    std::thread::sleep(Duration::from_millis(5));
    r
}

fn relaxed() -> KobukiConfig {
    KobukiConfig {
        stale_timeout: Duration::from_secs(2),
        deadman_timeout: Duration::from_secs(2),
        ..KobukiConfig::default()
    }
}

#[test]
fn pty_kobuki_drives_and_the_odometry_follows_the_truth() {
    let emu = PtyKobuki::spawn(KobukiEmulatorConfig::default()).unwrap();
    let link = cris::Link::Serial {
        path: emu.path().to_owned(),
        baud: 115_200,
    };
    let mut drv = Kobuki::open(&link, relaxed(), Timestamp::now()).unwrap();
    let end = Instant::now() + Duration::from_secs(20);
    while !drv.is_ready() {
        step(&mut drv, None).unwrap();
        assert!(Instant::now() < end, "not ready");
    }
    assert_eq!(drv.versions().firmware, Some((1, 2, 0)));
    let end = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < end {
        step(&mut drv, Some(Twist::new(0.2, 0.3))).unwrap();
    }
    assert_eq!(
        emu.snapshot().command,
        cris::kobuki::codec::twist_to_base_control(0.2, 0.3)
    );
    let end = Instant::now() + Duration::from_millis(300);
    while Instant::now() < end {
        step(&mut drv, Some(Twist::ZERO)).unwrap();
    }
    let s = emu.snapshot();
    let pose = drv.odometry().pose;
    assert!(s.truth.x > 0.2, "{:?}", s.truth);
    assert!(
        pose.distance_to(&s.truth) < 0.01,
        "{pose:?} vs {:?}",
        s.truth
    );
    drv.shutdown().unwrap();
    assert!(emu.wait_until(Duration::from_secs(5), |s| s.command == (0, 0)));
    let l = drv.link_stats();
    assert_eq!(l.frames_dropped(), 0, "{l}");
}

#[test]
fn the_probe_names_what_answers_or_why_nothing_does() {
    let emu = PtyKobuki::spawn(KobukiEmulatorConfig::default()).unwrap();
    let link = cris::Link::Serial {
        path: emu.path().to_owned(),
        baud: 115_200,
    };
    let r = probe(&link, Duration::from_secs(5)).unwrap();
    let s = r.to_string();
    assert!(
        s.contains(
            "Kobuki answers: firmware 1.2.0, hardware 1.0.4, battery 16.5 V, charger discharging"
        ),
        "{s}"
    );
    emu.with(|e| e.set_garbage_only(true));
    let e = probe(&link, Duration::from_millis(600)).unwrap_err();
    assert!(matches!(e, KobukiProbeError::Garbage { .. }), "{e}");
    emu.with(|e| {
        e.set_garbage_only(false);
        e.set_silent(true)
    });
    let e = probe(&link, Duration::from_millis(400))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no byte arrived"), "{e}");
    let e = probe(
        &cris::Link::parse("serial:/dev/ttyNoSuchKobuki").unwrap(),
        Duration::from_millis(100),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("cannot open: No such file"), "{e}");
}

#[test]
fn steady_state_frame_io_does_not_allocate() {
    // A robot streaming every millisecond, so that 3000 packets take seconds, not a minute.
    let emu = PtyKobuki::spawn(KobukiEmulatorConfig {
        period: Duration::from_millis(1),
        ..KobukiEmulatorConfig::default()
    })
    .unwrap();
    let link = cris::Link::Serial {
        path: emu.path().to_owned(),
        baud: 115_200,
    };
    let mut drv = Kobuki::open(&link, relaxed(), Timestamp::now()).unwrap();
    let end = Instant::now() + Duration::from_secs(20);
    while !drv.is_ready() {
        step(&mut drv, None).unwrap();
        assert!(Instant::now() < end, "not ready");
    }
    let twist = Twist::new(0.2, 0.1);
    for _ in 0..50 {
        step(&mut drv, Some(twist)).unwrap();
    }
    let start = drv.link_stats().frames_ok;
    let (result, allocs) = allocations_in(|| {
        let deadline = Instant::now() + Duration::from_secs(120);
        let mut cycles = 0u64;
        while drv.link_stats().frames_ok < start + 3000 && Instant::now() < deadline {
            let now = Timestamp::now();
            drv.set_twist(twist, now)
                .map_err(|_| BaseIoError::ArmTimeout)?;
            drv.update(now)?;
            std::hint::black_box((drv.odometry(), drv.wheel_speeds()));
            cycles += 1;
            std::thread::sleep(Duration::from_micros(500));
        }
        Ok::<u64, BaseIoError>(cycles)
    });
    let cycles = result.unwrap();
    let frames = drv.link_stats().frames_ok - start;
    assert!(frames >= 3000, "{frames} packets in {cycles} cycles");
    assert_eq!(
        allocs, 0,
        "{allocs} allocations over {frames} packets in {cycles} cycles"
    );
}
