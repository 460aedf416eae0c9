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
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use super::{Instance, RunError, RunOptions, RunReport, StopReason, build_actors, placement};
use crate::actor::RunControl;
use crate::clock::{Clock, Time};
use crate::registry::Registry;
use crate::topology::{ExecClass, Topology, Trigger};
use crate::trace::TraceDigest;
use crate::transport::fabric::Fabric;
use crate::transport::shm::WakeMode;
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

/// The event loop of one process's actors: the whole topology in a single-process run, one
/// node's actors in a lockstep run (see [`lockstep`](super::lockstep)).
pub(crate) struct SimCore {
    pub actors: Vec<Instance>,
    queue: BinaryHeap<Reverse<(Time, u64, usize, Event)>>,
    seq: u64,
    busy: Vec<bool>,
    rerun: Vec<bool>,
    trigger_pending: Vec<bool>,
    woken: Arc<Woken>,
    pub clock: Clock,
    pub control: Arc<RunControl>,
    pub now: Time,
    /// Once a stop is decided, only the completions of async ticks already under way are
    /// delivered (as on the wall clock, where a running tick finishes), then the run ends.
    pub stopping: Option<StopReason>,
    pub digest: Arc<TraceDigest>,
    /// Publishes the actors' status while the run lasts (when asked for).
    _status: Option<crate::status::StatusPublisher>,
}

impl SimCore {
    /// Builds the actors of this process (all, or `node`'s) and schedules their first ticks.
    pub fn new(
        topology: &Topology,
        registry: &Registry,
        options: &RunOptions,
        wake_mode: WakeMode,
    ) -> Result<(Self, Fabric), RunError> {
        let digest = Arc::new(TraceDigest::new());
        let mut taps: Vec<Arc<dyn Tap>> = vec![digest.clone()];
        taps.extend(options.taps.iter().cloned());
        let node = options.node.as_deref();
        let transport = placement::fabric(topology, registry, node, taps, wake_mode, options)?;
        let clock = Clock::sim();
        let control = Arc::new(RunControl::default());
        let woken = Arc::new(Woken::default());
        let actors = build_actors(
            topology,
            registry,
            node,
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
            options.replay.as_deref(),
        )?;
        let n = actors.len();
        let status = super::publish_status(topology, options, &clock, &actors, &transport);
        let mut core = Self {
            actors,
            queue: BinaryHeap::new(),
            seq: 0,
            busy: vec![false; n],
            rerun: vec![false; n],
            trigger_pending: vec![false; n],
            woken,
            clock,
            control,
            now: Time::ZERO,
            stopping: None,
            digest,
            _status: status,
        };
        for i in 0..n {
            if let Trigger::Rate { offset, .. } = core.actors[i].spec.trigger {
                core.schedule(Time::ZERO.after(offset), i, Event::Tick);
            }
        }
        // Messages published by start hooks wake their subscribers at time zero.
        core.collect_wakes();
        Ok((core, transport))
    }

    fn schedule(&mut self, t: Time, actor: usize, e: Event) {
        self.queue.push(Reverse((t, self.seq, actor, e)));
        self.seq += 1;
    }

    /// Schedules a trigger now for every actor woken since the last call, in wake order.
    pub fn collect_wakes(&mut self) {
        let woken =
            std::mem::take(&mut *self.woken.0.lock().unwrap_or_else(PoisonError::into_inner));
        for j in woken {
            if !self.trigger_pending[j] {
                self.trigger_pending[j] = true;
                self.schedule(self.now, j, Event::Trigger);
            }
        }
    }

    /// Time of the next event, if any.
    pub fn next_time(&self) -> Option<Time> {
        self.queue.peek().map(|Reverse((t, ..))| *t)
    }

    /// Whether an async tick is under way.
    pub fn busy(&self) -> bool {
        self.busy.iter().any(|b| *b)
    }

    /// Starts stopping for `reason` unless already stopping.
    pub fn stop(&mut self, reason: StopReason) {
        self.stopping.get_or_insert(reason);
    }

    /// Runs every event due at or before `limit`, in (time, sequence) order. Returns when the
    /// queue holds nothing more before `limit`, or when stopping and nothing is busy.
    pub fn run_through(&mut self, limit: Time, interrupt: &AtomicBool) {
        loop {
            if self.stopping.is_none() {
                if interrupt.load(Ordering::Relaxed) {
                    self.stopping = Some(StopReason::Interrupted);
                } else if self.control.stop_requested() {
                    self.stopping = Some(StopReason::Requested);
                }
            }
            if self.stopping.is_some() && !self.busy() {
                return;
            }
            match self.next_time() {
                Some(t) if t <= limit => {}
                _ => return,
            }
            let Some(Reverse((t, _, i, event))) = self.queue.pop() else {
                return;
            };
            if self.stopping.is_some() && event != Event::Complete {
                continue;
            }
            self.now = t;
            self.clock.set(t);
            self.handle(t, i, event);
            self.collect_wakes();
        }
    }

    fn handle(&mut self, t: Time, i: usize, event: Event) {
        let is_async = self.actors[i].spec.class == ExecClass::Async;
        match event {
            Event::Tick | Event::Trigger => {
                if event == Event::Trigger {
                    self.trigger_pending[i] = false;
                }
                if let (Event::Tick, Trigger::Rate { period, .. }) =
                    (event, &self.actors[i].spec.trigger)
                {
                    let next = t.after(*period);
                    self.schedule(next, i, Event::Tick);
                }
                let actor = &mut self.actors[i];
                if self.busy[i] {
                    match event {
                        Event::Trigger => self.rerun[i] = true,
                        _ => actor.live.add_overruns(1),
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
                        self.busy[i] = true;
                        let compute = actor
                            .actor
                            .compute_time()
                            .unwrap_or(actor.spec.compute_time);
                        self.schedule(t.after(compute), i, Event::Complete);
                    }
                } else {
                    actor.tick();
                }
            }
            Event::Complete => {
                self.busy[i] = false;
                if let Some(d) = &self.actors[i].deferral {
                    d.flush();
                }
                if std::mem::take(&mut self.rerun[i]) && !self.trigger_pending[i] {
                    self.trigger_pending[i] = true;
                    self.schedule(t, i, Event::Trigger);
                }
            }
        }
    }

    /// Runs the stop hooks and reports.
    pub fn finish(mut self, stop: StopReason) -> RunReport {
        for a in &mut self.actors {
            a.stop();
        }
        RunReport {
            elapsed: self.now.since(Time::ZERO),
            stop,
            actors: self.actors.iter().map(Instance::stats).collect(),
            digest: Some(self.digest.hex()),
            messages: self.digest.messages(),
            metrics: self.control.metrics().all(),
        }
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
    let single = RunOptions {
        node: None,
        ..options.clone()
    };
    let (mut core, _transport) = SimCore::new(topology, registry, &single, WakeMode::Polled)?;
    if let Some(ready) = &options.on_ready {
        ready();
    }
    let end = Time::ZERO.after(duration);
    core.run_through(end, &options.interrupt);
    let stop = match core.stopping {
        Some(reason) => reason,
        None if core.next_time().is_some() => {
            core.now = end;
            StopReason::Duration
        }
        None => StopReason::Idle,
    };
    Ok(core.finish(stop))
}
