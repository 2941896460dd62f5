//! The simulated base through the generic constructor, and its zero-allocation proof.

use std::time::Duration;

use cris::{RobotConfig, Timestamp, Twist, open_device};
use test_kit::alloc::allocations_in;

#[test]
fn steady_state_simulation_does_not_allocate() {
    let cfg = RobotConfig {
        sim: cris::sim::SimConfig {
            world: cris::sim::World::parse("rect:3,-3,3.2,3;circle:1,1.5,0.3;rect:-3,-3,-2.8,3")
                .unwrap(),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut t = Timestamp::from_millis(0);
    let mut robot = open_device("sim", &cfg, t).unwrap();
    let mut step = |robot: &mut Box<dyn cris::Robot>, i: u64| {
        t += Duration::from_millis(10);
        let w = if (i / 300).is_multiple_of(2) {
            0.4
        } else {
            -0.4
        };
        robot.set_twist(Twist::new(0.3, w), t).unwrap();
        robot.update(t).unwrap();
        std::hint::black_box((robot.odometry(), robot.bumpers(), robot.battery()));
    };
    for i in 0..100 {
        step(&mut robot, i);
    }
    let ((), allocations) = allocations_in(|| {
        for i in 100..10_100 {
            step(&mut robot, i);
        }
    });
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in 10000 simulation steps"
    );
}

#[test]
fn sim_device_string_opens_a_complete_robot() {
    let cfg = RobotConfig {
        sim: cris::sim::SimConfig {
            world: cris::sim::World::parse("rect:1.0,-2,1.2,2").unwrap(),
            slip_noise: 0.0,
            latency: Duration::ZERO,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut t = Timestamp::from_millis(0);
    let mut robot = open_device("sim", &cfg, t).unwrap();
    for _ in 0..600 {
        t += Duration::from_millis(10);
        robot.set_twist(Twist::new(0.3, 0.0), t).unwrap();
        robot.update(t).unwrap();
    }
    assert!(robot.bumpers().bump_left && robot.bumpers().bump_right);
    let x = robot.odometry().pose.x;
    assert!((x - 0.83).abs() < 0.005, "{x}");
    assert!(robot.battery().charge < 2.5);
    assert_eq!(robot.link_stats().frames_ok, 0);
}
