//! The H₂Arm system end to end, in deterministic mode.

use std::time::Duration;

use actors::h2arm::msgs::BlobObservation;
use runtime_core::exec::{RunOptions, sim};
use runtime_core::message::{Belief, Command, Vector, Vector3};
use system_tests::{Probe, load};

#[test]
#[ignore = "debug aid"]
fn debug_one_episode() {
    let t = load("topology/h2arm_quick.yaml");
    let probe = Probe::new();
    let options = RunOptions { taps: vec![probe.clone()], ..RunOptions::for_duration(Duration::from_secs(40)) };
    sim::run(&t, &actors::registry(), &options).expect("run");
    let obs = probe.messages::<BlobObservation>("camera", "observation");
    let truth = probe.messages::<Vector3>("arm", "blob");
    let beliefs = probe.messages::<Belief>("ekf", "belief");
    let cmds = probe.messages::<Command>("tracker", "command");
    let joints = probe.messages::<Vector>("arm", "joints");
    let est = probe.messages::<Vector>("llc", "joints");
    for (i, o) in obs.iter().enumerate().take(60) {
        let t_ns = o.header.stamp_ns;
        let tr = truth.iter().rev().find(|m| m.header.stamp_ns <= t_ns).map(|m| m.xyz).unwrap_or_default();
        let b = beliefs.iter().rev().find(|m| m.header.stamp_ns <= t_ns + 1).map(|m| [m.mean[0], m.mean[1], m.mean[2]]).unwrap_or_default();
        let c = cmds.iter().find(|m| m.header.stamp_ns > t_ns && m.header.stamp_ns < t_ns + 5_000_000).map(|m| m.as_slice().to_vec()).unwrap_or_default();
        let j = joints.iter().rev().find(|m| m.header.stamp_ns <= t_ns).map(|m| m.as_slice().to_vec()).unwrap_or_default();
        let je = est.iter().rev().find(|m| m.header.stamp_ns <= t_ns).map(|m| m.as_slice().to_vec()).unwrap_or_default();
        println!("{i:3} t={:.1} vis={} r={:?} truth={:?} belief={:?} eta={:?} q={:?} qest={:?}", t_ns as f64 * 1e-9, o.visible,
            o.r.map(|v| (v * 1000.0).round() / 1000.0), tr.map(|v| (v * 1000.0).round() / 1000.0), b.map(|v| (v * 1000.0).round() / 1000.0),
            c.iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>(), j.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>(),
            je.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>());
    }
}
