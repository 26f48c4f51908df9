//! What the trainer asks of a training step, whichever algorithm it is: an update on a
//! batch, the policy to publish, and a state to checkpoint; and the two ways to make one,
//! fresh for a config's algorithm or restored from a checkpoint's state.
//!
//! A state is the algorithm's networks, loose parameters (SAC's log α) and optimiser
//! records by name, so that the checkpoint writes any algorithm's without knowing it:
//! DDPG's names are `actor`, `critic`, `target_actor`, `target_critic` and the optimisers
//! `actor`, `critic` (the checkpoint layout of before SAC and TQC, unchanged); SAC's and
//! TQC's `actor`, `actor_log_std`, `critic{k}`, `target_critic{k}`, the parameter
//! `log_alpha` and the optimisers `actor`, `critic`, `alpha`.

use std::collections::BTreeMap;

use burn::prelude::Device;
use ker_proto::v1 as pb;
use serde::{Deserialize, Serialize};

use crate::batch::{Dims, TrainBatch};
use crate::config::{Algo, LearnerConfig};
use crate::ddpg::{Ddpg, StateError, UpdateStats};
use crate::networks::LayerParams;
use crate::normalizer::Normalizer;
use crate::sac::Sac;

/// One training step's algorithm, as the trainer drives it.
pub trait Agent: Send {
    fn config(&self) -> &LearnerConfig;
    fn dims(&self) -> Dims;
    /// Updates done so far.
    fn updates(&self) -> u64;
    fn update(&mut self, batch: &TrainBatch) -> UpdateStats;
    /// The policy the actors run, in the wire layout.
    fn policy(&self, version: u64, env_id: &str) -> pb::Policy;
    /// Everything a restore needs.
    fn snapshot(&self) -> Result<AgentState, StateError>;
}

/// A loose parameter: its burn id (optimiser states are keyed by it) and values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VectorParams {
    pub id: u64,
    pub values: Vec<f32>,
}

/// An agent's state by name, as a checkpoint stores it.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentState {
    pub config: LearnerConfig,
    pub dims: Dims,
    pub updates: u64,
    /// Seeds the algorithm's own draws (SAC's and TQC's action noise; unused by DDPG).
    pub seed: u64,
    pub networks: BTreeMap<String, Vec<LayerParams>>,
    pub vectors: BTreeMap<String, VectorParams>,
    /// burn's records of the optimisers' states.
    pub optimizers: BTreeMap<String, Vec<u8>>,
    pub obs_norm: Normalizer,
    pub goal_norm: Normalizer,
}

impl AgentState {
    /// The network `name`, or the error a restore gives without it.
    pub fn network(&self, name: &str) -> Result<&[LayerParams], StateError> {
        self.networks
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| StateError::Missing(format!("network {name}")))
    }

    pub fn optimizer(&self, name: &str) -> Result<Vec<u8>, StateError> {
        self.optimizers
            .get(name)
            .cloned()
            .ok_or_else(|| StateError::Missing(format!("{name} optimiser")))
    }
}

/// The optimisers an algorithm's state holds: a checkpoint that lacks one is damaged.
pub fn optimizer_names(algo: Algo) -> &'static [&'static str] {
    match algo {
        Algo::Ddpg => &["actor", "critic"],
        Algo::Sac | Algo::Tqc => &["actor", "critic", "alpha"],
    }
}

/// A fresh agent of `config.algo`; `seed` seeds its own draws.
pub fn fresh(config: LearnerConfig, dims: Dims, device: &Device, seed: u64) -> Box<dyn Agent> {
    match config.algo {
        Algo::Ddpg => Box::new(Ddpg::new(config, dims, device)),
        Algo::Sac | Algo::Tqc => Box::new(Sac::new(config, dims, device, seed)),
    }
}

/// The agent a checkpoint's state describes.
pub fn restore(state: AgentState, device: &Device) -> Result<Box<dyn Agent>, StateError> {
    Ok(match state.config.algo {
        Algo::Ddpg => Box::new(Ddpg::restore(state, device)?),
        Algo::Sac | Algo::Tqc => Box::new(Sac::restore(state, device)?),
    })
}
