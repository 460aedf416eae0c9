//! An async monitor: scores tracking (RMS error since the last tick), publishes episode events,
//! ends episodes after `episode_s` and the run after `episodes`, logging each episode's score.
//! It also notes when the setpoint's publisher restarted (its sequence numbers start over).
//!
//! Its simulated compute time grows with the number of samples it processes, an example of an
//! actor declaring its own compute-time model for deterministic mode.

use std::time::Duration;

use runtime_core::message::{EpisodeEvent, EpisodePhase, Scalar};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

/// Parameters of [`TrackingMonitor`].
#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrackingMonitorParams {
    /// Length of an episode, s; none: one endless episode.
    #[serde(default)]
    pub episode_s: Option<f64>,
    /// Stop the run after this many episodes.
    #[serde(default)]
    pub episodes: Option<u64>,
    /// Simulated cost of scoring one sample, µs.
    #[serde(default = "default_cost")]
    pub cost_per_sample_us: f64,
}

fn default_cost() -> f64 {
    50.0
}

impl Params for TrackingMonitorParams {
    fn validate(&self) -> Result<(), ParamError> {
        if let Some(e) = self.episode_s {
            ParamError::positive("episode_s", e)?;
        }
        if self.episodes == Some(0) {
            return Err(ParamError::new("episodes", "expected at least 1"));
        }
        ParamError::non_negative("cost_per_sample_us", self.cost_per_sample_us)
    }
}

/// See the module docs.
pub struct TrackingMonitor {
    p: TrackingMonitorParams,
    measurement: Input<Scalar>,
    setpoint: Input<Scalar>,
    rms_out: Output<Scalar>,
    events: Output<EpisodeEvent>,
    episode_start: Time,
    processed: usize,
    episode_sq_error: f64,
    episode_samples: u64,
    setpoint_seq: u64,
}

impl Actor for TrackingMonitor {
    type Params = TrackingMonitorParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::queue::<Scalar>("measurement", 1024, "measured positions, every one"),
        PortSpec::latest::<Scalar>("setpoint", "desired position"),
        PortSpec::output::<Scalar>(
            "rms_error",
            "RMS tracking error of the samples since the last tick, m",
        ),
        PortSpec::output::<EpisodeEvent>("episode", "episode starts and ends"),
    ];

    fn build(p: TrackingMonitorParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            measurement: ports.input("measurement")?,
            setpoint: ports.input("setpoint")?,
            rms_out: ports.output("rms_error")?,
            events: ports.output("episode")?,
            episode_start: Time::ZERO,
            processed: 0,
            episode_sq_error: 0.0,
            episode_samples: 0,
            setpoint_seq: 0,
            p,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.publish_event(ctx, EpisodePhase::Started, 0.0)
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Some(&setpoint) = self.setpoint.latest() else {
            return Ok(());
        };
        if setpoint.header.seq < self.setpoint_seq {
            // A new publisher instance numbers from 1 again: its process was restarted.
            tracing::info!(
                "setpoint publisher restarted (sequence {} -> {})",
                self.setpoint_seq,
                setpoint.header.seq
            );
        }
        self.setpoint_seq = setpoint.header.seq;
        let sp = setpoint.value;
        let (mut sum, mut n) = (0.0, 0usize);
        while let Some(m) = self.measurement.recv() {
            if m.value.is_finite() {
                sum += (sp - m.value).powi(2);
                n += 1;
            }
        }
        self.processed = n;
        if n > 0 {
            self.rms_out.publish(Scalar {
                value: (sum / n as f64).sqrt(),
                ..Default::default()
            })?;
            self.episode_sq_error += sum;
            self.episode_samples += n as u64;
        }
        if let Some(len) = self.p.episode_s
            && ctx.now().since(self.episode_start).as_secs_f64() >= len
        {
            let rms = (self.episode_sq_error / self.episode_samples.max(1) as f64).sqrt();
            tracing::info!(
                "episode {}: RMS tracking error {rms:.4} m over {} samples",
                ctx.episode() + 1,
                self.episode_samples
            );
            self.publish_event(ctx, EpisodePhase::Succeeded, rms)?;
            if self.p.episodes.is_some_and(|n| ctx.episode() + 1 >= n) {
                ctx.request_stop();
            } else {
                ctx.request_reset();
            }
        }
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        self.episode_start = ctx.now();
        self.episode_sq_error = 0.0;
        self.episode_samples = 0;
        self.measurement.clear();
        if let Err(e) = self.publish_event(ctx, EpisodePhase::Started, 0.0) {
            tracing::warn!("episode event lost: {e}");
        }
    }

    fn compute_time(&self) -> Option<Duration> {
        Some(Duration::from_secs_f64(
            self.processed as f64 * self.p.cost_per_sample_us * 1e-6,
        ))
    }
}

impl TrackingMonitor {
    fn publish_event(
        &mut self,
        ctx: &Context,
        phase: EpisodePhase,
        value: f64,
    ) -> Result<(), ActorError> {
        self.events.publish(EpisodeEvent {
            episode: ctx.episode(),
            phase: phase as u32,
            steps: self.episode_samples,
            value,
            ..Default::default()
        })?;
        Ok(())
    }
}
