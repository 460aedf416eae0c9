//! The realtime policy path: ticks that never allocate while weights are hot-swapped, and a
//! swap that changes the policy's outputs exactly at the expected tick.
//!
//! This binary counts allocations with its own global allocator: every allocation made on a
//! thread while it is inside a realtime actor's tick (`in_realtime_tick`) is counted.

use std::time::Duration;

use runtime_core::exec::realtime::in_realtime_tick;
use runtime_core::exec::{RunOptions, sim, wall};
use runtime_core::message::Command;
use runtime_core::swap::SwapEvent;
use runtime_core::{Actor, ActorError, BuildError, Context, PortSpec, Ports};
use system_tests::{NoParams, Probe, load_str};

/// Counts allocations inside realtime ticks.
#[global_allocator]
static ALLOCATOR: system_tests::CountingAllocator =
    system_tests::CountingAllocator::new(in_realtime_tick);

/// A realtime actor that allocates in its tick: the counter must see it.
struct Allocating;

impl Actor for Allocating {
    type Params = NoParams;
    const PORTS: &'static [PortSpec] = &[];
    fn build(_: NoParams, _ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self)
    }
    fn tick(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        std::hint::black_box(vec![0u8; 64]);
        Ok(())
    }
}

const POLICY: &str = "
name: rt_alloc
actors:
  drill: { kind: h2arm.drill, rate_hz: 1000 }
  policy:
    kind: gru.policy
    class: realtime
    rate_hz: 1000
    offset_ms: 0.5
    priority: 60
    params:
      models: [{ name: cdl, layers: 2, hidden: 50, regressor: 3, output: cartesian }]
      swap: { action_limit: 100.0 }
  trainer:
    kind: bc.weights_source
    class: async
    rate_hz: 8
    params: { models: [{ name: cdl, layers: 2, hidden: 50, regressor: 3, output: cartesian }] }
connections:
  - drill.setup -> policy.setup
  - drill.observation -> policy.observation
  - trainer.weights -> policy.weights
";

/// One test, so that no other test's realtime ticks run at the same time in this binary.
#[test]
fn realtime_ticks_never_allocate_while_weights_are_swapped() {
    let t = load_str(POLICY).expect("valid topology");
    ALLOCATOR.reset();
    let report = wall::run(
        &t,
        &actors::registry(),
        &RunOptions::for_duration(Duration::from_millis(1500)),
    )
    .expect("run");
    let policy = report
        .actors
        .iter()
        .find(|a| a.name == "policy")
        .expect("policy");
    assert_eq!(
        ALLOCATOR.count(),
        0,
        "allocations inside realtime ticks: {report}"
    );
    assert!(policy.ticks >= 700, "{report}");
    assert!(
        policy.swaps >= 5,
        "weights were swapped in while ticking: {report}"
    );
    assert_eq!((policy.refused, policy.errors), (0, 0), "{report}");
    assert!(policy.wakeup.is_some(), "wake-up latencies were measured");

    // The counter works: a realtime actor that allocates is caught.
    let mut registry = actors::registry();
    registry.register::<Allocating>("test.allocating", "allocates every tick");
    let t = runtime_core::topology::parse_str(
        "name: rt_alloc_caught\nactors:\n  a: { kind: test.allocating, class: realtime, rate_hz: 200 }\n",
        std::path::Path::new("caught.yaml"),
        &registry,
    )
    .expect("valid");
    wall::run(
        &t,
        &registry,
        &RunOptions::for_duration(Duration::from_millis(200)),
    )
    .expect("run");
    assert!(
        ALLOCATOR.count() >= 10,
        "the counting allocator sees allocations in realtime ticks"
    );
}

/// Two identical policies take the same weight offers; the second gates them in shadow mode
/// for longer than the run, so it keeps version 1. Their commands are equal up to the swap
/// and differ from the swap's tick on.
#[test]
fn a_swap_changes_the_policy_output_exactly_at_the_expected_tick() {
    let text = "
name: swap_tick
clock: sim
actors:
  drill: { kind: h2arm.drill, rate_hz: 100 }
  live:
    kind: gru.policy
    rate_hz: 100
    offset_ms: 1
    params: { models: &m [{ name: cdl, layers: 2, hidden: 16, regressor: 3, output: cartesian }] }
  held:
    kind: gru.policy
    rate_hz: 100
    offset_ms: 1
    params: { models: *m, swap: { shadow_ticks: 100000 } }
  trainer: { kind: bc.weights_source, class: async, rate_hz: 1, offset_ms: 250, params: { models: *m } }
connections:
  - drill.setup -> live.setup
  - drill.observation -> live.observation
  - drill.setup -> held.setup
  - drill.observation -> held.observation
  - trainer.weights -> live.weights
  - trainer.weights -> held.weights
";
    let t = load_str(text).expect("valid topology");
    let probe = Probe::new();
    let options = RunOptions {
        taps: vec![probe.clone()],
        ..RunOptions::for_duration(Duration::from_millis(1600))
    };
    sim::run(&t, &actors::registry(), &options).expect("run");
    let swaps: Vec<SwapEvent> = probe.messages("live", "swaps");
    let kinds: Vec<(u64, u64)> = swaps.iter().map(|e| (e.kind, e.version)).collect();
    assert_eq!(
        kinds,
        vec![(SwapEvent::APPLIED, 1), (SwapEvent::APPLIED, 2)]
    );
    let held: Vec<(u64, u64)> = probe
        .messages::<SwapEvent>("held", "swaps")
        .iter()
        .map(|e| (e.kind, e.version))
        .collect();
    assert_eq!(held, vec![(SwapEvent::APPLIED, 1), (SwapEvent::SHADOW, 2)]);

    // The swap lands at the first tick of `live` after version 2 was published.
    let all = probe.all();
    let offer2 = all
        .iter()
        .enumerate()
        .filter(|(_, r)| r.actor == "trainer" && r.port == "weights")
        .nth(1)
        .map(|(i, _)| i)
        .expect("a second offer");
    let first_after = all[offer2..]
        .iter()
        .find(|r| r.actor == "live" && r.port == "command")
        .map(|r| {
            <Command as runtime_core::Message>::from_bytes(&r.bytes)
                .expect("command")
                .header
                .stamp_ns
        })
        .expect("a command after the offer");
    let swap = swaps[1];
    assert_eq!(
        swap.header.stamp_ns, first_after,
        "swapped at the next tick"
    );
    assert_eq!(
        swap.tick,
        first_after / 10_000_000,
        "tick index of a 100 Hz actor"
    );

    let live: Vec<Command> = probe.messages("live", "command");
    let held: Vec<Command> = probe.messages("held", "command");
    assert_eq!(live.len(), held.len());
    let mut differ_from = None;
    for (a, b) in live.iter().zip(&held) {
        assert_eq!(a.header.stamp_ns, b.header.stamp_ns);
        if a.as_slice() != b.as_slice() && differ_from.is_none() {
            differ_from = Some(a.header.stamp_ns);
        }
        if differ_from.is_none() {
            assert!(
                a.header.stamp_ns < swap.header.stamp_ns,
                "equal only before the swap"
            );
        }
    }
    assert_eq!(
        differ_from,
        Some(swap.header.stamp_ns),
        "outputs change at the swap's tick"
    );
}
