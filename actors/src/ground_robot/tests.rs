//! Actor-level tests of the ground robot: one actor on fake ports and a simulated clock.

use std::collections::HashMap;
use std::sync::Arc;

use runtime_core::actor::RunControl;
use runtime_core::message::Blob;
use runtime_core::transport::inproc::InProcess;
use runtime_core::transport::{InputMode, TopicKey, Transport};
use runtime_core::{Actor, Clock, Context, Ports};

use super::msgs::{Joystick, Phase, PolicyStatus, RunSetup, Scan, to_ranges};
use super::policy::{PolicyActor, PolicyParams};
use super::steering::{CLASSES, NetParams, PolicySpec, STRAIGHT};
use crate::nn::{Architecture, Weights};

fn key(a: &str, p: &str) -> TopicKey {
    TopicKey::new("t", a, p)
}

/// A policy file of small random networks for 1081-beam scans.
fn policy_file(net: &NetParams, version: u64) -> Vec<u8> {
    let spec = PolicySpec {
        beams: 1081,
        net: net.clone(),
    };
    let tensors: HashMap<String, Vec<f32>> = spec
        .tensor_shapes()
        .into_iter()
        .enumerate()
        .map(|(k, (name, shape))| {
            let n: usize = shape.iter().product();
            let v = (0..n)
                .map(|i| (((i * 7919 + k * 104_729) % 2001) as f32 / 1000.0 - 1.0) * 0.3)
                .collect();
            (name, v)
        })
        .collect();
    Weights {
        spec,
        tensors,
        version,
    }
    .to_safetensors()
    .expect("a policy file")
}

#[test]
fn the_policy_steers_on_good_scans_and_stops_the_car_on_bad_ones() {
    let (t, clock) = (InProcess::new(), Clock::sim());
    let inputs = [
        ("scan", key("lidar", "scan")),
        ("setup", key("study", "setup")),
        ("weights", key("trainer", "policy")),
    ];
    let mut ports = Ports::for_test(
        "t",
        "policy",
        PolicyActor::PORTS,
        &inputs,
        t.clone(),
        clock.clone(),
    );
    let net = NetParams {
        channels: vec![4, 8],
        features: 16,
        hidden: 16,
        ..NetParams::default()
    };
    let params: PolicyParams = serde_json::from_value(serde_json::json!({
        "net": { "channels": [4, 8], "features": 16, "hidden": 16 }
    }))
    .expect("params");
    let mut policy = PolicyActor::build(params, &mut ports).expect("build");
    let mut offers = t.blob_publisher(&key("trainer", "policy")).expect("pub");
    let mut setup = t
        .publisher::<RunSetup>(&key("study", "setup"))
        .expect("pub");
    let mut scans = t.publisher::<Scan>(&key("lidar", "scan")).expect("pub");
    let mut commands = t
        .subscriber::<Joystick>(&key("policy", "command"), InputMode::Queue(16), None)
        .expect("sub");
    let mut status = t
        .subscriber::<PolicyStatus>(&key("policy", "status"), InputMode::Latest, None)
        .expect("sub");
    let mut ctx = Context::new("policy", 1, clock, None, Arc::new(RunControl::default()));
    policy.start(&mut ctx).expect("start");
    setup
        .send(&RunSetup {
            phase: Phase::Laps as u64,
            ..Default::default()
        })
        .expect("send");
    offers
        .send(&Blob::new("safetensors", policy_file(&net, 1)))
        .expect("send");
    policy.tick(&mut ctx).expect("tick");
    assert_eq!(status.try_recv().map(|s| s.version), Some(1), "swapped in");

    let good: Vec<f32> = (0..1081).map(|i| 1.0 + (i % 37) as f32 * 0.1).collect();
    let mut seq = 0;
    let mut send = |ranges: &[f32], beams: u32| {
        seq += 1;
        scans
            .send(&Scan {
                beams,
                seq,
                fov: 4.71,
                max_range: 10.0,
                ranges: to_ranges(ranges),
                ..Default::default()
            })
            .expect("send");
    };
    send(&good, 1081);
    policy.tick(&mut ctx).expect("tick");
    let c = commands.try_recv().expect("a command");
    assert!((c.class as usize) < CLASSES && c.speed > 0.0, "{c:?}");

    // A short scan and a NaN range: each refused, counted, and the car told to stop.
    send(&good[..700], 700);
    policy.tick(&mut ctx).expect("tick");
    let stop = commands.try_recv().expect("a stop");
    assert_eq!((stop.class as usize, stop.speed), (STRAIGHT, 0.0));
    let mut nan = good.clone();
    nan[500] = f32::NAN;
    send(&nan, 1081);
    policy.tick(&mut ctx).expect("tick");
    assert_eq!(commands.try_recv().map(|c| c.speed), Some(0.0));
    let s = status.try_recv().expect("status");
    assert_eq!((s.refused_scans, s.refused), (2, 0));

    // Good scans drive again; a file for other networks is refused and the policy stays.
    send(&good, 1081);
    policy.tick(&mut ctx).expect("tick");
    assert!(commands.try_recv().is_some_and(|c| c.speed > 0.0));
    let other = NetParams {
        hidden: 8,
        ..net.clone()
    };
    offers
        .send(&Blob::new("safetensors", policy_file(&other, 2)))
        .expect("send");
    policy.tick(&mut ctx).expect("tick");
    let s = status.try_recv().expect("status");
    assert_eq!((s.version, s.refused), (1, 1));
}
