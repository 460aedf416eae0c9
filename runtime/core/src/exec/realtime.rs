//! The realtime path of the wall-clock executor: a periodic thread that wakes on absolute
//! deadlines of the monotonic clock.
//!
//! - Wake-ups are `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, the call cyclictest
//!   measures the machine with, so the two are compared like for like; the latency (wake time
//!   minus deadline) of every wake-up goes into the actor's histogram.
//! - A `realtime` actor's thread gets SCHED_FIFO and CPU affinity from the topology (a warning
//!   and a fallback where refused), the process's memory is locked (`mlockall`) and the thread's
//!   stack pre-faulted, so that no page fault lands in a tick; per-thread state the transport
//!   allocates on first use is set up before the first tick too.
//! - A tick that ends after the next deadline is a *miss*. When the thread falls a whole
//!   period behind, the overrun policy decides: `skip` (the default) drops the missed periods
//!   and counts them as overruns; `catch_up` runs them back to back.
//! - While a realtime tick runs, [`in_realtime_tick`] is true on its thread: a test's counting
//!   allocator uses it to prove that ticks never allocate.

use std::cell::Cell;
use std::sync::Once;
use std::time::Duration;

use super::Instance;
use crate::actor::RunControl;
use crate::topology::{ExecClass, OverrunPolicy};

/// How long one sleep lasts at most, so that a stop request is seen.
const STOP_POLL_NS: u64 = 20_000_000;
/// Stack pre-faulted on a realtime thread.
const PREFAULT_STACK: usize = 256 * 1024;

thread_local! {
    static IN_TICK: Cell<bool> = const { Cell::new(false) };
}

/// Whether the calling thread is inside a realtime actor's tick.
pub fn in_realtime_tick() -> bool {
    IN_TICK.with(Cell::get)
}

/// Nanoseconds of the monotonic clock (the one `Instant` reads on Linux).
fn mono_ns() -> u64 {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a valid out-pointer; CLOCK_MONOTONIC always exists.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }
    #[cfg(not(unix))]
    {
        static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
        START
            .get_or_init(std::time::Instant::now)
            .elapsed()
            .as_nanos() as u64
    }
}

/// Sleeps until `deadline_ns` of the monotonic clock.
fn sleep_until_ns(deadline_ns: u64) {
    #[cfg(target_os = "linux")]
    {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        while unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        } == libc::EINTR
        {}
    }
    #[cfg(not(target_os = "linux"))]
    {
        let now = mono_ns();
        if deadline_ns > now {
            std::thread::sleep(Duration::from_nanos(deadline_ns - now));
        }
    }
}

/// Sleeps until `deadline_ns` or a stop request; returns the wake-up latency, or `None` if it
/// stopped.
fn wait(deadline_ns: u64, control: &RunControl) -> Option<u64> {
    loop {
        if control.stop_requested() {
            return None;
        }
        let now = mono_ns();
        if now >= deadline_ns {
            return Some(now - deadline_ns);
        }
        if deadline_ns - now > STOP_POLL_NS {
            sleep_until_ns(now + STOP_POLL_NS);
            continue;
        }
        sleep_until_ns(deadline_ns);
        let woke = mono_ns();
        return (!control.stop_requested()).then_some(woke.saturating_sub(deadline_ns));
    }
}

/// Runs a periodic thread actor until the run stops or the actor is disabled.
pub(crate) fn periodic_loop(
    inst: &mut Instance,
    period: Duration,
    offset: Duration,
    control: &RunControl,
) {
    let realtime = inst.spec.class == ExecClass::Realtime;
    if realtime {
        prepare_thread(&inst.spec.name, inst.spec.priority, inst.spec.cpu);
    } else if let Some(cpu) = inst.spec.cpu {
        pin(&inst.spec.name, cpu);
    }
    let period_ns = period.as_nanos().max(1) as u64;
    let start = inst.ctx.clock().start_instant() + offset;
    let now = std::time::Instant::now();
    let mut deadline = mono_ns() + start.saturating_duration_since(now).as_nanos() as u64;
    deadline = deadline.saturating_sub(now.saturating_duration_since(start).as_nanos() as u64);
    // Periods that passed while the run was still starting (slow start hooks) were never the
    // actor's to run: begin at the next one, in phase, without counting them as late.
    let ready = mono_ns();
    if ready > deadline {
        deadline += (ready - deadline).div_ceil(period_ns) * period_ns;
    }
    while let Some(late) = wait(deadline, control) {
        inst.live.woke_late(Duration::from_nanos(late));
        IN_TICK.with(|t| t.set(realtime));
        let alive = inst.tick();
        IN_TICK.with(|t| t.set(false));
        if !alive {
            break;
        }
        deadline += period_ns;
        let now = mono_ns();
        if now > deadline {
            // The tick ended after the next period began.
            inst.live.deadline_missed();
        }
        if now >= deadline + period_ns && inst.spec.overrun == OverrunPolicy::Skip {
            let behind = (now - deadline) / period_ns;
            inst.live.add_overruns(behind);
            deadline += behind * period_ns;
        }
    }
}

/// Memory locking (once per process), scheduling, affinity and a pre-faulted stack for the
/// calling realtime thread; each refusal is a warning and the run goes on without it.
fn prepare_thread(actor: &str, priority: Option<u8>, cpu: Option<usize>) {
    static LOCK: Once = Once::new();
    #[cfg(target_os = "linux")]
    {
        LOCK.call_once(|| {
            // SAFETY: plain syscall with valid flags.
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
                tracing::warn!(
                    "locking memory refused ({}); a realtime tick may take a page fault \
                     (raise `ulimit -l` or run with CAP_IPC_LOCK)",
                    std::io::Error::last_os_error()
                );
            }
        });
        if let Some(p) = priority {
            let param = libc::sched_param {
                sched_priority: i32::from(p),
            };
            // SAFETY: plain syscall on the current thread with a valid parameter struct.
            let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
            if rc != 0 {
                tracing::warn!(
                    actor,
                    "SCHED_FIFO priority {p} refused ({}); running with normal priority \
                     (run as root or with CAP_SYS_NICE, or raise `ulimit -r`)",
                    std::io::Error::last_os_error()
                );
            }
        }
        if let Some(c) = cpu {
            pin(actor, c);
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        LOCK.call_once(|| {});
        if priority.is_some() || cpu.is_some() {
            tracing::warn!(
                actor,
                "realtime priority and pinning are only supported on Linux"
            );
        }
    }
    prefault_stack();
    // The in-process transport reads its subscriber lists through arc-swap, which gives each
    // thread a slot on its first read (an allocation): take it now, not in the first tick.
    std::hint::black_box(arc_swap::ArcSwap::from_pointee(0u8).load().clone());
}

/// Pins the calling thread to `cpu`, with a warning where refused.
fn pin(actor: &str, cpu: usize) {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: cpu_set_t is plain data; CPU_SET bounds-checks against the set size.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc != 0 {
            tracing::warn!(
                actor,
                "pinning to CPU {cpu} refused ({}); running unpinned",
                std::io::Error::last_os_error()
            );
        }
    }
    #[cfg(not(target_os = "linux"))]
    tracing::warn!(actor, "pinning to CPU {cpu} is only supported on Linux");
}

/// Touches the stack the ticks will use, so its pages are mapped (and locked) before the first.
#[inline(never)]
fn prefault_stack() {
    let mut stack = [0u8; PREFAULT_STACK];
    for i in (0..PREFAULT_STACK).step_by(4096) {
        // SAFETY: in bounds; volatile so that the writes are not optimised away.
        unsafe { std::ptr::write_volatile(stack.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&stack);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleeps_wake_after_their_deadline() {
        let control = RunControl::default();
        for _ in 0..20 {
            let deadline = mono_ns() + 200_000;
            let late = wait(deadline, &control).expect("not stopped");
            assert!(mono_ns() >= deadline);
            assert!(late < 1_000_000_000, "late by {late} ns");
        }
    }

    #[test]
    fn a_stop_request_ends_a_long_wait() {
        let control = RunControl::default();
        control.request_stop();
        assert_eq!(wait(mono_ns() + 10_000_000_000, &control), None);
    }

    #[test]
    fn the_in_tick_flag_is_per_thread() {
        IN_TICK.with(|t| t.set(true));
        assert!(in_realtime_tick());
        assert!(!std::thread::spawn(in_realtime_tick).join().expect("thread"));
        IN_TICK.with(|t| t.set(false));
        assert!(!in_realtime_tick());
    }
}
