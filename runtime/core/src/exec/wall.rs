//! The wall-clock executor: actors run concurrently in real time.
//!
//! - `realtime` and `thread` actors get their own OS thread. A periodic one sleeps until
//!   absolute deadlines (`start + k·period`) of the monotonic clock, so jitter does not
//!   accumulate; see [`realtime`](super::realtime) for wake-up latency, misses, the overrun
//!   policy, and what a `realtime` actor gets on top (SCHED_FIFO, affinity, locked memory).
//!   An event-driven one parks until a message on an `on:` input wakes it.
//! - `async` actors are tokio tasks; each tick runs on tokio's blocking pool, so a long plan
//!   or training epoch never holds up a worker, let alone a realtime thread.
//!
//! Shutdown: when the duration elapses, an actor requests a stop, or the caller's interrupt
//! flag is set (Ctrl-C), the stop flag is raised, sleeping threads are woken, every loop ends
//! after its current tick, and the stop hooks run in topology order on the calling thread.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

use super::{Instance, RunError, RunOptions, RunReport, StopReason, build_actors, placement};
use crate::actor::RunControl;
use crate::clock::Clock;
use crate::registry::Registry;
use crate::topology::{ExecClass, Topology, Trigger};
use crate::transport::Wake;
use crate::transport::shm::WakeMode;

/// How often sleeping loops look at the stop flag.
const STOP_POLL: Duration = Duration::from_millis(20);

/// Wakes a parked actor thread.
#[derive(Default)]
struct ThreadWake {
    pending: AtomicBool,
    thread: OnceLock<Thread>,
}

impl Wake for ThreadWake {
    fn wake(&self) {
        self.pending.store(true, Ordering::Release);
        if let Some(t) = self.thread.get() {
            t.unpark();
        }
    }
}

/// Wakes an async actor's task.
#[derive(Default)]
struct TaskWake {
    notify: tokio::sync::Notify,
}

impl Wake for TaskWake {
    fn wake(&self) {
        self.notify.notify_one();
    }
}

enum Waker {
    None,
    Thread(Arc<ThreadWake>),
    Task(Arc<TaskWake>),
}

/// Runs `topology` in real time until `options.duration` elapses (if given), an actor requests
/// a stop, or `options.interrupt` is set.
pub fn run(
    topology: &Topology,
    registry: &Registry,
    options: &RunOptions,
) -> Result<RunReport, RunError> {
    let (duration, interrupt) = (options.duration, &options.interrupt);
    let node = options.node.as_deref();
    let transport = placement::fabric(
        topology,
        registry,
        node,
        options.taps.clone(),
        WakeMode::Threads,
        options,
    )?;
    let clock = Clock::wall();
    let control = Arc::new(RunControl::default());
    if options.status {
        control.enable_remote();
    }
    let mut wakers = Vec::new();
    let actors = build_actors(
        topology,
        registry,
        node,
        &transport,
        &clock,
        &control,
        |_, spec| {
            let (waker, wake): (Waker, Option<Arc<dyn Wake>>) = match (&spec.trigger, spec.class) {
                (Trigger::Rate { .. }, _) => (Waker::None, None),
                (Trigger::On(_), ExecClass::Async) => {
                    let w = Arc::new(TaskWake::default());
                    (Waker::Task(w.clone()), Some(w))
                }
                (Trigger::On(_), _) => {
                    let w = Arc::new(ThreadWake::default());
                    (Waker::Thread(w.clone()), Some(w))
                }
            };
            wakers.push(waker);
            wake
        },
        false,
        options.replay.as_deref(),
    )?;
    let _status = super::publish_status(topology, options, &clock, &actors, &transport);
    if let Some(ready) = &options.on_ready {
        ready();
    }
    let started = Instant::now();
    let tokio = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("runtime-async")
        .enable_time()
        .build()?;

    let mut threads: Vec<(usize, JoinHandle<Instance>)> = Vec::new();
    let mut tasks: Vec<(usize, tokio::task::JoinHandle<Option<Instance>>)> = Vec::new();
    let mut parked: Vec<Thread> = Vec::new();
    for (i, (inst, waker)) in actors.into_iter().zip(wakers).enumerate() {
        let control = Arc::clone(&control);
        match (inst.spec.class, waker) {
            (ExecClass::Async, waker) => {
                let wake = match waker {
                    Waker::Task(w) => Some(w),
                    _ => None,
                };
                tasks.push((i, tokio.spawn(async_loop(inst, wake, control))));
            }
            (_, waker) => {
                let wake = match waker {
                    Waker::Thread(w) => Some(w),
                    _ => None,
                };
                let handle = thread::Builder::new()
                    .name(format!("actor-{}", inst.spec.name))
                    .spawn(move || thread_loop(inst, wake, control))?;
                parked.push(handle.thread().clone());
                threads.push((i, handle));
            }
        }
    }

    let stop = loop {
        if interrupt.load(Ordering::Relaxed) {
            break StopReason::Interrupted;
        }
        if control.stop_requested() {
            break StopReason::Requested;
        }
        if let Some(d) = duration {
            let left = d.saturating_sub(started.elapsed());
            if left.is_zero() {
                break StopReason::Duration;
            }
            thread::sleep(left.min(STOP_POLL));
        } else {
            thread::sleep(STOP_POLL);
        }
    };
    control.request_stop();
    for t in &parked {
        t.unpark();
    }
    let elapsed = started.elapsed();
    let mut finished: Vec<(usize, Instance)> = Vec::new();
    for (i, handle) in threads {
        match handle.join() {
            Ok(inst) => finished.push((i, inst)),
            Err(_) => tracing::error!("an actor thread died outside its tick"),
        }
    }
    for (i, task) in tasks {
        match tokio.block_on(task) {
            Ok(Some(inst)) => finished.push((i, inst)),
            Ok(None) => {}
            Err(e) => tracing::error!("an async actor task failed: {e}"),
        }
    }
    finished.sort_by_key(|(i, _)| *i);
    for (_, inst) in &mut finished {
        inst.stop();
    }
    tokio.shutdown_timeout(Duration::from_secs(1));
    Ok(RunReport {
        elapsed,
        stop,
        actors: finished.iter().map(|(_, i)| i.stats()).collect(),
        digest: None,
        messages: 0,
        metrics: control.metrics().all(),
    })
}

fn thread_loop(
    mut inst: Instance,
    wake: Option<Arc<ThreadWake>>,
    control: Arc<RunControl>,
) -> Instance {
    match (&inst.spec.trigger, wake) {
        (Trigger::Rate { period, offset, .. }, _) => {
            let (period, offset) = (*period, *offset);
            super::realtime::periodic_loop(&mut inst, period, offset, &control);
        }
        (Trigger::On(_), Some(wake)) => {
            let _ = wake.thread.set(thread::current());
            while !control.stop_requested() {
                if wake.pending.swap(false, Ordering::AcqRel) {
                    if !inst.tick() {
                        break;
                    }
                } else {
                    thread::park_timeout(STOP_POLL);
                }
            }
        }
        (Trigger::On(_), None) => {
            tracing::error!(actor = %inst.spec.name, "event-driven actor without a wake handle")
        }
    }
    inst
}

async fn async_loop(
    mut inst: Instance,
    wake: Option<Arc<TaskWake>>,
    control: Arc<RunControl>,
) -> Option<Instance> {
    let mut interval = match inst.spec.trigger {
        Trigger::Rate { period, offset, .. } => {
            let start = tokio::time::Instant::from_std(inst.ctx.clock().start_instant() + offset);
            let mut i = tokio::time::interval_at(start, period);
            i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            Some(i)
        }
        Trigger::On(_) => None,
    };
    while !control.stop_requested() {
        let due = match (&mut interval, &wake) {
            (Some(interval), _) => tokio::time::timeout(STOP_POLL, interval.tick())
                .await
                .is_ok(),
            (None, Some(w)) => tokio::time::timeout(STOP_POLL, w.notify.notified())
                .await
                .is_ok(),
            (None, None) => false,
        };
        if !due {
            continue;
        }
        match tokio::task::spawn_blocking(move || {
            let alive = inst.tick();
            (inst, alive)
        })
        .await
        {
            Ok((back, alive)) => {
                inst = back;
                if !alive {
                    break;
                }
            }
            Err(e) => {
                // Ticks catch their own panics; this is a cancelled blocking task.
                tracing::error!("async actor tick task failed: {e}");
                return None;
            }
        }
    }
    Some(inst)
}
