//! The DDPG + HER training step (baselines' `DDPG`): critic regression on clipped
//! one-step targets from the target networks, actor ascent on the critic with an L2
//! penalty on actions, polyak-averaged targets, and the running input normalisers.

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use ker_proto::v1 as pb;

use crate::agent::{Agent, AgentState};
use crate::batch::{Dims, TrainBatch};
use crate::config::LearnerConfig;
use crate::networks::{ImportError, Mlp, scalar};
use crate::normalizer::{Normalizer, network_inputs};

/// Losses and diagnostics of one update, for progress output and TensorBoard.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: f32,
    pub actor_loss: f32,
    pub q_mean: f32,
    /// Mean of the clipped targets y the critic regresses on.
    pub target_q_mean: f32,
    /// L2 norms of each network's gradients over all its parameters, before Adam.
    pub critic_grad_norm: f32,
    pub actor_grad_norm: f32,
    /// SAC/TQC: the entropy coefficient this update weighed the entropy with.
    pub alpha: Option<f32>,
    /// SAC/TQC: the mean log-density of the policy's actions on the batch (−entropy).
    pub log_prob_mean: Option<f32>,
}

pub struct Ddpg {
    pub config: LearnerConfig,
    pub dims: Dims,
    /// The autodiff device the main networks train on.
    device: Device,
    actor: Mlp,
    critic: Mlp,
    /// On the plain device: never differentiated.
    target_actor: Mlp,
    target_critic: Mlp,
    actor_optim: ModuleOptimizer,
    critic_optim: ModuleOptimizer,
    pub obs_norm: Normalizer,
    pub goal_norm: Normalizer,
    pub updates: u64,
}

impl Ddpg {
    /// `device` is a plain device; the networks train on its autodiff decoration.
    pub fn new(config: LearnerConfig, dims: Dims, device: &Device) -> Self {
        let device = device.clone().autodiff();
        let inputs = dims.obs + dims.goal;
        let actor = Mlp::new(inputs, config.hidden, config.layers, dims.action, &device);
        let critic = Mlp::new(
            inputs + dims.action,
            config.hidden,
            config.layers,
            1,
            &device,
        );
        let adam = AdamConfig::new().with_epsilon(config.adam_epsilon);
        Self {
            target_actor: actor.valid(),
            target_critic: critic.valid(),
            actor,
            critic,
            actor_optim: adam.init(),
            critic_optim: adam.init(),
            obs_norm: Normalizer::new(dims.obs, config.norm_eps, config.norm_clip, config.clip_obs),
            goal_norm: Normalizer::new(
                dims.goal,
                config.norm_eps,
                config.norm_clip,
                config.clip_obs,
            ),
            updates: 0,
            config,
            dims,
            device,
        }
    }

    fn inputs<const N: usize>(&self, observations: [&[f32]; N], goals: &[f32]) -> [Vec<f32>; N] {
        network_inputs(&self.obs_norm, &self.goal_norm, observations, goals)
    }

    /// One update of the critic and the actor on a batch; moves the targets every
    /// `target_every` updates.
    ///
    /// Both gradients come from the parameters before the update, as in baselines (one
    /// `sess.run` for both, then both Adam steps), so the two passes are independent and run
    /// side by side on rayon's pool, and so do the two Adam steps: flex splits only matrix
    /// products across cores, which these 256-wide layers keep only partly busy
    /// (learner/bench/compare_torch.sh measures the gain).
    pub fn update(&mut self, batch: &TrainBatch) -> UpdateStats {
        self.obs_norm.update(&batch.observations);
        self.goal_norm.update(&batch.goals);
        let c = &self.config;
        let n = batch.rows;
        let width = self.dims.obs + self.dims.goal;
        let [x, x2] = self.inputs(
            [&batch.observations, &batch.next_observations],
            &batch.goals,
        );
        let x = Tensor::<2>::from_data(TensorData::new(x, [n, width]), &self.device);

        let critic_step = || {
            // y = clip(r + γ·Q'(o', g, μ'(o', g)), −clip_return, 0), without gradients (for
            // 0/1 rewards the range is [0, clip_return]).
            let plain = self.device.clone().inner();
            let x2 = Tensor::<2>::from_data(TensorData::new(x2, [n, width]), &plain);
            let a2 = self
                .target_actor
                .act(x2.clone(), c.max_u)
                .div_scalar(c.max_u);
            let q2 = self.target_critic.forward(Tensor::cat(vec![x2, a2], 1));
            let r = Tensor::<2>::from_data(TensorData::new(batch.rewards.clone(), [n, 1]), &plain);
            let (lo, hi) = if batch.positive_rewards {
                (0.0, c.clip_return)
            } else {
                (-c.clip_return, 0.0)
            };
            let y = (r + q2.mul_scalar(c.gamma)).clamp(lo, hi);
            let target_q_mean = scalar(y.clone().mean());
            let y = Tensor::<2>::from_data(y.into_data(), &self.device);

            let u: Vec<f32> = batch.actions.iter().map(|a| a / c.max_u).collect();
            let u = Tensor::<2>::from_data(TensorData::new(u, [n, self.dims.action]), &self.device);
            let q = self.critic.forward(Tensor::cat(vec![x.clone(), u], 1));
            let q_mean = scalar(q.clone().mean());
            let loss = (q - y).square().mean();
            let value = scalar(loss.clone());
            let grads = GradientsParams::from_grads(loss.backward(), &self.critic);
            let norm = self.critic.grad_norm(&grads);
            (grads, [value, q_mean, target_q_mean, norm])
        };
        let actor_step = || {
            // The critic's weights are constants here: only the path to the actor's weights
            // is differentiated (their gradients would be thrown away).
            let pi = self.actor.act(x.clone(), c.max_u).div_scalar(c.max_u);
            let q_pi = self
                .critic
                .clone()
                .no_grad()
                .forward(Tensor::cat(vec![x.clone(), pi.clone()], 1));
            let loss = q_pi.mean().neg() + pi.square().mean().mul_scalar(c.action_l2);
            let value = scalar(loss.clone());
            let grads = GradientsParams::from_grads(loss.backward(), &self.actor);
            let norm = self.actor.grad_norm(&grads);
            (grads, [value, norm])
        };
        let (
            (critic_grads, [critic_loss, q_mean, target_q_mean, critic_grad_norm]),
            (actor_grads, [actor_loss, actor_grad_norm]),
        ) = rayon::join(critic_step, actor_step);
        let Self {
            critic,
            actor,
            critic_optim,
            actor_optim,
            ..
        } = self;
        let (new_critic, new_actor) = rayon::join(
            || critic_optim.step(c.critic_lr, critic.clone(), critic_grads),
            || actor_optim.step(c.actor_lr, actor.clone(), actor_grads),
        );
        (*critic, *actor) = (new_critic, new_actor);

        self.updates += 1;
        if self.updates.is_multiple_of(c.target_every) {
            self.target_actor = std::mem::replace(&mut self.target_actor, self.actor.valid())
                .polyak_from(&self.actor, c.polyak);
            self.target_critic = std::mem::replace(&mut self.target_critic, self.critic.valid())
                .polyak_from(&self.critic, c.polyak);
        }
        UpdateStats {
            critic_loss,
            actor_loss,
            q_mean,
            target_q_mean,
            critic_grad_norm,
            actor_grad_norm,
            alpha: None,
            log_prob_mean: None,
        }
    }

    /// The deterministic policy μ(o, g) the actors run, in the wire layout.
    pub fn policy(&self, version: u64, env_id: &str) -> pb::Policy {
        pb::Policy {
            version,
            env_id: env_id.to_owned(),
            obs: Some(self.obs_norm.to_proto()),
            goal: Some(self.goal_norm.to_proto()),
            layers: self.actor.valid().to_proto_layers(),
            max_action: self.config.max_u,
            updates: self.updates,
            ..Default::default()
        }
    }

    /// Actions of the current actor for raw observations and goals (rows), as the actors
    /// would compute them: for tests against the numpy forward pass.
    pub fn act(&self, observations: &[f32], goals: &[f32]) -> Vec<f32> {
        let rows = goals.len() / self.dims.goal;
        let [x] = self.inputs([observations], goals);
        let plain = self.device.clone().inner();
        let x = Tensor::<2>::from_data(
            TensorData::new(x, [rows, self.dims.obs + self.dims.goal]),
            &plain,
        );
        self.actor
            .valid()
            .act(x, self.config.max_u)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 actions")
    }

    /// Rebuilds a learner from a checkpoint's state (see [`crate::agent`] for the names).
    pub fn restore(state: AgentState, device: &Device) -> Result<Self, StateError> {
        check_normalizers(&state.obs_norm, &state.goal_norm, state.dims)?;
        let mut d = Self::new(state.config.clone(), state.dims, device);
        let plain = d.device.clone().inner();
        let import = |net: Mlp, name: &str, device: &Device| {
            net.import(state.network(name)?, device)
                .map_err(|source| StateError::Network {
                    network: name.replace('_', " "),
                    source,
                })
        };
        d.actor = import(d.actor, "actor", &d.device)?;
        d.critic = import(d.critic, "critic", &d.device)?;
        d.target_actor = import(d.target_actor, "target_actor", &plain)?;
        d.target_critic = import(d.target_critic, "target_critic", &plain)?;
        let bytes = |name| {
            state
                .optimizer(name)
                .map(burn::tensor::Bytes::from_bytes_vec)
        };
        d.actor_optim = d
            .actor_optim
            .from_bytes(bytes("actor")?)
            .map_err(optimizer("actor"))?;
        d.critic_optim = d
            .critic_optim
            .from_bytes(bytes("critic")?)
            .map_err(optimizer("critic"))?;
        d.obs_norm = state.obs_norm;
        d.goal_norm = state.goal_norm;
        d.updates = state.updates;
        Ok(d)
    }
}

impl Agent for Ddpg {
    fn config(&self) -> &LearnerConfig {
        &self.config
    }

    fn dims(&self) -> Dims {
        self.dims
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn update(&mut self, batch: &TrainBatch) -> UpdateStats {
        Ddpg::update(self, batch)
    }

    fn policy(&self, version: u64, env_id: &str) -> pb::Policy {
        Ddpg::policy(self, version, env_id)
    }

    fn snapshot(&self) -> Result<AgentState, StateError> {
        let bytes = |name: &str, optim: &ModuleOptimizer| {
            let bytes = optim.into_bytes().map_err(optimizer(name))?;
            Ok::<_, StateError>((name.to_owned(), bytes.to_vec()))
        };
        Ok(AgentState {
            networks: [
                ("actor", &self.actor),
                ("critic", &self.critic),
                ("target_actor", &self.target_actor),
                ("target_critic", &self.target_critic),
            ]
            .into_iter()
            .map(|(name, net)| (name.to_owned(), net.export()))
            .collect(),
            vectors: Default::default(),
            optimizers: [
                bytes("actor", &self.actor_optim)?,
                bytes("critic", &self.critic_optim)?,
            ]
            .into(),
            config: self.config.clone(),
            dims: self.dims,
            updates: self.updates,
            seed: 0,
            obs_norm: self.obs_norm.clone(),
            goal_norm: self.goal_norm.clone(),
        })
    }
}

/// Why a learner's state cannot be restored or saved.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("the state has no {0}")]
    Missing(String),
    #[error("the {network}'s parameters: {source}")]
    Network {
        network: String,
        source: ImportError,
    },
    /// burn's optimiser records give only a Debug form, kept here as text.
    #[error("the {which} optimiser's state: {reason}")]
    Optimizer { which: String, reason: String },
    #[error("the {which} normaliser's statistics are not {dim} wide, or its count is not a count")]
    Normalizer { which: &'static str, dim: usize },
}

/// Refuses a checkpoint's normaliser statistics that are not of the task's widths.
pub(crate) fn check_normalizers(
    obs: &Normalizer,
    goal: &Normalizer,
    dims: Dims,
) -> Result<(), StateError> {
    for (which, norm, dim) in [("observation", obs, dims.obs), ("goal", goal, dims.goal)] {
        if !norm.fits(dim) {
            return Err(StateError::Normalizer { which, dim });
        }
    }
    Ok(())
}

/// Maps burn's optimiser-record error, which has only a Debug form, to `which`'s.
pub(crate) fn optimizer<E: std::fmt::Debug>(which: &str) -> impl Fn(E) -> StateError {
    let which = which.to_owned();
    move |e| StateError::Optimizer {
        which: which.clone(),
        reason: format!("{e:?}"),
    }
}
