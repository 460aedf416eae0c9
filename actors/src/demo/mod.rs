//! A mass–spring–damper under PID control: the smallest system that exercises every part of the
//! runtime (periodic, event-driven and async actors, latest-value and queue inputs, seeded noise,
//! episodes), so the runtime's tests do not depend on any paper's system.
//!
//! `setpoint → pid → plant → sensor → pid`, with an async `monitor` that scores tracking and
//! ends episodes.

pub mod load;
mod monitor;
mod pid;
mod plant;
mod sensor;
mod setpoint;

pub use monitor::TrackingMonitor;
pub use pid::Pid;
pub use plant::MassSpring;
pub use sensor::PositionSensor;
pub use setpoint::Setpoint;

use runtime_core::Registry;

/// Registers the demo kinds.
pub fn register(r: &mut Registry) {
    r.register::<Setpoint>("demo.setpoint", "square-wave set-point generator")
        .register::<MassSpring>(
            "demo.mass_spring",
            "mass–spring–damper plant, force in, position out",
        )
        .register::<PositionSensor>(
            "demo.position_sensor",
            "position sensor with seeded Gaussian noise",
        )
        .register::<Pid>(
            "demo.pid",
            "PID position controller with output limit and anti-windup",
        )
        .register::<TrackingMonitor>(
            "demo.tracking_monitor",
            "async tracking-error monitor that ends episodes",
        )
        .register::<load::Load>(
            "demo.load",
            "keeps a core busy with matrix products, like a trainer",
        );
}
