//! The deterministic executor: one thread, discrete events on simulated time.
//!
//! Events are `(time, sequence)`-ordered: the sequence number breaks ties in the order events
//! were scheduled, so the run never depends on hash order, thread timing or machine speed.
//!
//! - A periodic actor has a `Tick` event every period, starting at its `offset_ms` (default
//!   zero); ties between actors go in file order.
//! - A message published to an `on:` input wakes its actor: a `Trigger` event is scheduled at
//!   the current time, after everything already scheduled for it. Several wakes before the
//!   trigger runs coalesce into one tick (the actor drains its inputs), as on the wall clock.
//! - An `async` actor ticks at once on its inputs of that moment, but what it publishes is held
//!   back and delivered by a `Complete` event at `now + compute time` (its own
//!   [`Actor::compute_time`](crate::Actor::compute_time) or the topology's `compute_time_ms`).
//!   While busy it does not tick again; a trigger that arrives meanwhile makes it tick once
//!   more on completion, a periodic tick that falls due meanwhile is skipped and counted.
//!
//! When an actor requests a stop (or the run is interrupted), async ticks already under way
//! still complete and deliver; nothing else runs.
//!
//! Every publication goes through a [`TraceDigest`], whose hex the run reports.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, PoisonError};

use super::{RunError, RunOptions, RunReport, StopReason, Taps, build_actors};
use crate::actor::RunControl;
use crate::clock::{Clock, Time};
use crate::registry::Registry;
use crate::topology::{ExecClass, Topology, Trigger};
use crate::trace::TraceDigest;
use crate::transport::fabric::Fabric;
use crate::transport::inproc::InProcess;
use crate::transport::{Tap, Wake};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Event {
    Tick,
    Trigger,
    Complete,
}

/// Collects the actors woken during one event, in wake order.
#[derive(Default)]
struct Woken(Mutex<Vec<usize>>);

struct SimWake {
    actor: usize,
    woken: Arc<Woken>,
}

impl Wake for SimWake {
    fn wake(&self) {
        self.woken
            .0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(self.actor);
    }
}

/// Runs `topology` deterministically for `options.duration` of simulated time (or until an
/// actor asks to stop, or `options.interrupt` is set).
pub fn run(
    topology: &Topology,
    registry: &Registry,
    options: &RunOptions,
) -> Result<RunReport, RunError> {
    let duration = options.duration.ok_or(RunError::NoDuration)?;
    let interrupt = &options.interrupt;
    let digest = Arc::new(TraceDigest::new());
    let mut taps: Vec<Arc<dyn Tap>> = vec![digest.clone()];
    taps.extend(options.taps.iter().cloned());
    let transport = Fabric::local(InProcess::with_tap(Arc::new(Taps(taps))));
    let clock = Clock::sim();
    let control = Arc::new(RunControl::default());
    let woken = Arc::new(Woken::default());
    let mut actors = build_actors(
        topology,
        registry,
        None,
        &transport,
        &clock,
        &control,
        |actor, spec| {
            matches!(spec.trigger, Trigger::On(_)).then(|| {
                Arc::new(SimWake {
                    actor,
                    woken: Arc::clone(&woken),
                }) as Arc<dyn Wake>
            })
        },
        true,
    )?;

    let end = Time::ZERO.after(duration);
    let mut queue: BinaryHeap<Reverse<(Time, u64, usize, Event)>> = BinaryHeap::new();
    let mut seq = 0u64;
    let mut schedule = |queue: &mut BinaryHeap<_>, t: Time, actor: usize, e: Event| {
        queue.push(Reverse((t, seq, actor, e)));
        seq += 1;
    };
    let n = actors.len();
    let (mut busy, mut rerun, mut trigger_pending) =
        (vec![false; n], vec![false; n], vec![false; n]);
    for (i, a) in actors.iter().enumerate() {
        if let Trigger::Rate { offset, .. } = a.spec.trigger {
            schedule(&mut queue, Time::ZERO.after(offset), i, Event::Tick);
        }
    }
    // Messages published by start hooks wake their subscribers at time zero.
    for i in std::mem::take(&mut *woken.0.lock().unwrap_or_else(PoisonError::into_inner)) {
        if !trigger_pending[i] {
            trigger_pending[i] = true;
            schedule(&mut queue, Time::ZERO, i, Event::Trigger);
        }
    }

    let mut now = Time::ZERO;
    // Once a stop is decided, only the completions of async ticks already under way are
    // delivered (as on the wall clock, where a running tick finishes), then the run ends.
    let mut stopping: Option<StopReason> = None;
    let stop = loop {
        if stopping.is_none() {
            if interrupt.load(Ordering::Relaxed) {
                stopping = Some(StopReason::Interrupted);
            } else if control.stop_requested() {
                stopping = Some(StopReason::Requested);
            }
        }
        if let Some(reason) = stopping
            && !busy.iter().any(|b| *b)
        {
            break reason;
        }
        let Some(Reverse((t, _, i, event))) = queue.pop() else {
            break stopping.unwrap_or(StopReason::Idle);
        };
        if t > end {
            now = end;
            break stopping.unwrap_or(StopReason::Duration);
        }
        if stopping.is_some() && event != Event::Complete {
            continue;
        }
        now = t;
        clock.set(t);
        let actor = &mut actors[i];
        let is_async = actor.spec.class == ExecClass::Async;
        match event {
            Event::Tick | Event::Trigger => {
                if event == Event::Trigger {
                    trigger_pending[i] = false;
                }
                if let (Event::Tick, Trigger::Rate { period, .. }) = (event, &actor.spec.trigger) {
                    schedule(&mut queue, t.after(*period), i, Event::Tick);
                }
                if busy[i] {
                    match event {
                        Event::Trigger => rerun[i] = true,
                        _ => actor.stats.overruns += 1,
                    }
                } else if is_async {
                    let deferral = actor.deferral.clone();
                    if let Some(d) = &deferral {
                        d.set_active(true);
                    }
                    let alive = actor.tick();
                    if let Some(d) = &deferral {
                        d.set_active(false);
                    }
                    if alive {
                        busy[i] = true;
                        let compute = actor
                            .actor
                            .compute_time()
                            .unwrap_or(actor.spec.compute_time);
                        schedule(&mut queue, t.after(compute), i, Event::Complete);
                    }
                } else {
                    actor.tick();
                }
            }
            Event::Complete => {
                busy[i] = false;
                if let Some(d) = &actor.deferral {
                    d.flush();
                }
                if std::mem::take(&mut rerun[i]) && !trigger_pending[i] {
                    trigger_pending[i] = true;
                    schedule(&mut queue, t, i, Event::Trigger);
                }
            }
        }
        for j in std::mem::take(&mut *woken.0.lock().unwrap_or_else(PoisonError::into_inner)) {
            if !trigger_pending[j] {
                trigger_pending[j] = true;
                schedule(&mut queue, t, j, Event::Trigger);
            }
        }
    };
    for a in &mut actors {
        a.stop();
    }
    Ok(RunReport {
        elapsed: now.since(Time::ZERO),
        stop,
        actors: actors.into_iter().map(|a| a.stats).collect(),
        digest: Some(digest.hex()),
        messages: digest.messages(),
        metrics: control.metrics().all(),
    })
}
