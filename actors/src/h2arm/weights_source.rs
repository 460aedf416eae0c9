//! A weights source: publishes a fresh, versioned weights offer for every policy model on each
//! tick — freshly initialised networks of the models' architectures (PyTorch's initialisation,
//! seeded by the actor's generator).
//!
//! It stands in for a trainer wherever what matters is the weights' path rather than their
//! quality: policies taking offers live, offers crossing hosts (the link-loss test of
//! docs/hosts.md), swap and refusal drills. Versions start at 1 and rise by one per tick.

use runtime_core::message::Blob;
use runtime_core::{
    Actor, ActorError, BuildError, Context, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::gru::{self, ModelSpec};
use super::policy::check_models;

/// Parameters of [`WeightsSource`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WeightsSourceParams {
    /// The models to make weights for (the policy's list).
    pub models: Vec<ModelSpec>,
    /// Sign the offers with this Ed25519 key (`runtime keygen`), for policies that trust it.
    #[serde(default)]
    pub signing_key: Option<std::path::PathBuf>,
}

impl Params for WeightsSourceParams {
    fn validate(&self) -> Result<(), ParamError> {
        check_models(&self.models)
    }
}

/// Publishes versioned weights for every model on each tick.
pub struct WeightsSource {
    models: Vec<ModelSpec>,
    weights: Output<Blob>,
    version: u64,
    signer: runtime_core::swap::Signer,
}

impl Actor for WeightsSource {
    type Params = WeightsSourceParams;
    const PORTS: &'static [PortSpec] = &[PortSpec::blob_output(
        "weights",
        "versioned weight offers, safetensors",
    )];

    fn build(p: WeightsSourceParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            signer: runtime_core::swap::Signer::new(p.signing_key.as_deref())?,
            models: p.models,
            weights: ports.blob_output("weights")?,
            version: 0,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.version += 1;
        for spec in &self.models {
            let norm = gru::identity(spec.output_dim());
            let bytes = spec
                .network(ctx.rng(), &norm)
                .and_then(|net| spec.weights(&net, self.version))
                .map_err(|e| ActorError::Source(Box::new(e)))?
                .to_safetensors()
                .map_err(|e| ActorError::Source(Box::new(e)))
                .and_then(|b| self.signer.sign(b))?;
            self.weights.publish(Blob::new("safetensors", bytes))?;
        }
        tracing::info!(version = self.version, "weights offered");
        Ok(())
    }
}
