//! The SAC and TQC training step: one gradient step as Stable-Baselines3's `SAC.train` and
//! sb3-contrib's `TQC.train` take it, in their order:
//!
//! 1. the policy samples actions for o (ε₁); log α steps on −mean(log α · (log π + H̄))
//!    with the log-densities held constant, and α = exp(log α) from before that step
//!    weighs the entropy below;
//! 2. the target from the next observation and the policy's own next action (ε₂), through
//!    the target critics: SAC y = r + γ·(min_k Q'_k − α·log π'); TQC the pooled, sorted
//!    quantiles of every target critic with the top `drop_quantiles × critics` dropped,
//!    less α·log π', times γ, plus r;
//! 3. the critics step on 0.5·Σ_k mean((Q_k − y)²) (SAC) or the quantile Huber loss (TQC);
//! 4. the actor steps on mean(α·log π − Q(o, π)) through the critics as they are after
//!    their step: min over the twins (SAC), the mean of every quantile (TQC);
//! 5. the target critics move by polyak every `target_every` updates.
//!
//! Unlike DDPG's, nothing is clipped (SB3 does not clip): the targets carry the entropy
//! bonus. The noise of update k is drawn from a generator seeded by (seed, k), so a resumed
//! run draws what the unbroken run would have drawn.

use std::collections::BTreeMap;

use burn::module::{Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use ker_proto::v1 as pb;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

use crate::agent::{Agent, AgentState, VectorParams};
use crate::batch::{Dims, TrainBatch};
use crate::config::{Algo, LearnerConfig};
use crate::ddpg::{StateError, UpdateStats, check_normalizers, optimizer};
use crate::gaussian_actor::GaussianActor;
use crate::networks::{Ensemble, scalar};
use crate::normalizer::{Normalizer, network_inputs};
use crate::quantile::{quantile_huber, truncated};

/// log α, the entropy coefficient's logarithm: the one parameter of its own optimiser.
#[derive(Module, Debug)]
pub struct Temperature {
    pub log_alpha: Param<Tensor<1>>,
}

pub struct Sac {
    pub config: LearnerConfig,
    pub dims: Dims,
    /// The autodiff device the actor, the critics and log α train on.
    device: Device,
    pub(crate) actor: GaussianActor,
    pub(crate) critics: Ensemble,
    /// On the plain device: never differentiated.
    pub(crate) target_critics: Ensemble,
    pub(crate) temperature: Temperature,
    pub(crate) actor_optim: ModuleOptimizer,
    pub(crate) critic_optim: ModuleOptimizer,
    pub(crate) alpha_optim: ModuleOptimizer,
    pub obs_norm: Normalizer,
    pub goal_norm: Normalizer,
    pub updates: u64,
    /// With the update count, seeds each update's noise.
    pub seed: u64,
}

/// The standard normal draws one update uses: ε₁ for the actions on o, ε₂ for the next
/// actions, each [rows, action] row-major.
pub struct Noise {
    pub current: Vec<f32>,
    pub next: Vec<f32>,
}

impl Noise {
    /// Draws for `rows` rows of `action` values from a generator seeded by (seed, update):
    /// Box–Muller on two uniforms per pair of values.
    pub fn draw(seed: u64, update: u64, rows: usize, action: usize) -> Self {
        let mut rng = SmallRng::seed_from_u64(seed ^ update.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mut normals = |count: usize| -> Vec<f32> {
            let mut v = Vec::with_capacity(count + 1);
            while v.len() < count {
                let u1: f64 = 1.0 - rng.random::<f64>();
                let u2: f64 = rng.random::<f64>();
                let r = (-2.0 * u1.ln()).sqrt();
                let angle = std::f64::consts::TAU * u2;
                v.push((r * angle.cos()) as f32);
                v.push((r * angle.sin()) as f32);
            }
            v.truncate(count);
            v
        };
        let current = normals(rows * action);
        let next = normals(rows * action);
        Self { current, next }
    }
}

fn matrix(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

impl Sac {
    /// `device` is a plain device; the networks train on its autodiff decoration.
    /// `config.algo` picks SAC's twin critics or TQC's quantile critics.
    pub fn new(config: LearnerConfig, dims: Dims, device: &Device, seed: u64) -> Self {
        let device = device.clone().autodiff();
        let inputs = dims.obs + dims.goal;
        let outputs = match config.algo {
            Algo::Tqc => config.quantiles,
            _ => 1,
        };
        let actor = GaussianActor::new(inputs, config.hidden, config.layers, dims.action, &device);
        let critics = Ensemble::new(
            config.critics,
            inputs + dims.action,
            config.hidden,
            config.layers,
            outputs,
            &device,
        );
        let log_alpha = Tensor::<1>::from_data(
            TensorData::new(vec![config.initial_alpha.ln()], [1]),
            &device,
        );
        let adam = AdamConfig::new().with_epsilon(config.adam_epsilon);
        let norm = |dim| Normalizer::new(dim, config.norm_eps, config.norm_clip, config.clip_obs);
        Self {
            target_critics: critics.valid(),
            actor,
            critics,
            temperature: Temperature {
                log_alpha: Param::from_tensor(log_alpha),
            },
            actor_optim: adam.init(),
            critic_optim: adam.init(),
            alpha_optim: adam.init(),
            obs_norm: norm(dims.obs),
            goal_norm: norm(dims.goal),
            updates: 0,
            seed,
            config,
            dims,
            device,
        }
    }

    /// One update with this update's noise.
    pub fn update(&mut self, batch: &TrainBatch) -> UpdateStats {
        let noise = Noise::draw(self.seed, self.updates, batch.rows, self.dims.action);
        self.update_with_noise(batch, &noise)
    }

    /// One update with the given noise (for tests against a reference that draws its own).
    pub fn update_with_noise(&mut self, batch: &TrainBatch, noise: &Noise) -> UpdateStats {
        self.obs_norm.update(&batch.observations);
        self.goal_norm.update(&batch.goals);
        let c = self.config.clone();
        let (n, a) = (batch.rows, self.dims.action);
        let width = self.dims.obs + self.dims.goal;
        let plain = self.device.clone().inner();
        let range = (c.log_std_min, c.log_std_max);
        let [x, x2] = network_inputs(
            &self.obs_norm,
            &self.goal_norm,
            [&batch.observations, &batch.next_observations],
            &batch.goals,
        );
        let x = matrix(x, [n, width], &self.device);

        // 1. The policy's actions on o; α's step, on the log-densities held constant.
        let pi = self.actor.sample(
            x.clone(),
            matrix(noise.current.clone(), [n, a], &self.device),
            range,
        );
        let log_prob = matrix(
            pi.log_prob
                .clone()
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32"),
            [n, 1],
            &self.device,
        );
        let log_prob_mean = scalar(log_prob.clone().mean());
        let log_alpha = self.temperature.log_alpha.val();
        let alpha = scalar(log_alpha.clone()).exp();
        let target_entropy = c.target_entropy_per_dim * a as f32;
        let alpha_loss = (log_alpha.reshape([1, 1]).expand([n, 1])
            * log_prob.add_scalar(target_entropy))
        .mean()
        .neg();
        let grads = GradientsParams::from_grads(alpha_loss.backward(), &self.temperature);
        self.temperature = self
            .alpha_optim
            .step(c.alpha_lr, self.temperature.clone(), grads);

        // 2. The target, without gradients.
        let x2 = matrix(x2, [n, width], &plain);
        let next = self.actor.valid().sample(
            x2.clone(),
            matrix(noise.next.clone(), [n, a], &plain),
            range,
        );
        let next_q = self
            .target_critics
            .forward(Tensor::cat(vec![x2, next.actions], 1));
        let r = matrix(batch.rewards.clone(), [n, 1], &plain);
        let bonus = next.log_prob.mul_scalar(alpha);
        let y = match c.algo {
            Algo::Tqc => {
                let next_q = next_q.into_data().try_to_vec::<f32>().expect("f32");
                let atoms = truncated(&next_q, c.critics, c.quantiles, c.drop_quantiles);
                let width = atoms.len() / n;
                let atoms = matrix(atoms, [n, width], &plain);
                r.expand([n, width]) + (atoms - bonus.expand([n, width])).mul_scalar(c.gamma)
            }
            _ => r + (next_q.reshape([n, c.critics]).min_dim(1) - bonus).mul_scalar(c.gamma),
        };
        let target_q_mean = scalar(y.clone().mean());

        // 3. The critics' step.
        let u: Vec<f32> = batch.actions.iter().map(|v| v / c.max_u).collect();
        let q = self.critics.forward(Tensor::cat(
            vec![x.clone(), matrix(u, [n, a], &self.device)],
            1,
        ));
        let q_mean = scalar(q.clone().mean());
        let (critic_loss_value, critic_loss) = match c.algo {
            Algo::Tqc => {
                let current = q.clone().into_data().try_to_vec::<f32>().expect("f32");
                let target = y.into_data().try_to_vec::<f32>().expect("f32");
                let fit = quantile_huber(&current, q.dims(), &target);
                (fit.loss, fit.surrogate(q))
            }
            // 0.5·Σ_k mean((Q_k − y)²) = 0.5·critics·mean over every (row, k).
            _ => {
                let y = Tensor::<2>::from_data(y.into_data(), &self.device);
                let loss = (q.reshape([n, c.critics]) - y.expand([n, c.critics]))
                    .square()
                    .mean()
                    .mul_scalar(0.5 * c.critics as f32);
                (scalar(loss.clone()), loss)
            }
        };
        let grads = GradientsParams::from_grads(critic_loss.backward(), &self.critics);
        let critic_grad_norm = self.critics.grad_norm(&grads);
        self.critics = self
            .critic_optim
            .step(c.critic_lr, self.critics.clone(), grads);

        // 4. The actor's step, through the critics after theirs (constants here).
        let q_pi = self
            .critics
            .clone()
            .no_grad()
            .forward(Tensor::cat(vec![x, pi.actions], 1));
        let q_pi = match c.algo {
            Algo::Tqc => q_pi.mean_dim(2).mean_dim(1).reshape([n, 1]),
            _ => q_pi.reshape([n, c.critics]).min_dim(1),
        };
        let actor_loss = (pi.log_prob.mul_scalar(alpha) - q_pi).mean();
        let actor_loss_value = scalar(actor_loss.clone());
        let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
        let actor_grad_norm = self.actor.grad_norm(&grads);
        self.actor = self.actor_optim.step(c.actor_lr, self.actor.clone(), grads);

        // 5. The targets.
        self.updates += 1;
        if self.updates.is_multiple_of(c.target_every) {
            self.target_critics = std::mem::replace(&mut self.target_critics, self.critics.valid())
                .polyak_from(&self.critics, c.polyak);
        }
        UpdateStats {
            critic_loss: critic_loss_value,
            actor_loss: actor_loss_value,
            q_mean,
            target_q_mean,
            critic_grad_norm,
            actor_grad_norm,
            alpha: Some(alpha),
            log_prob_mean: Some(log_prob_mean),
        }
    }

    /// The deterministic policy tanh(m(o, g)) the eval actors run, with the log-std head the
    /// training actors sample with, in the wire layout.
    pub fn policy(&self, version: u64, env_id: &str) -> pb::Policy {
        let actor = self.actor.valid();
        pb::Policy {
            version,
            env_id: env_id.to_owned(),
            obs: Some(self.obs_norm.to_proto()),
            goal: Some(self.goal_norm.to_proto()),
            layers: actor.body.to_proto_layers(),
            max_action: self.config.max_u,
            updates: self.updates,
            algorithm: match self.config.algo {
                Algo::Tqc => pb::Algorithm::Tqc,
                _ => pb::Algorithm::Sac,
            } as i32,
            log_std: Some(actor.log_std_proto()),
            log_std_min: self.config.log_std_min,
            log_std_max: self.config.log_std_max,
        }
    }

    /// Deterministic actions for raw observations and goals (rows), as the eval actors
    /// compute them.
    pub fn act(&self, observations: &[f32], goals: &[f32]) -> Vec<f32> {
        let rows = goals.len() / self.dims.goal;
        let [x] = network_inputs(&self.obs_norm, &self.goal_norm, [observations], goals);
        let plain = self.device.clone().inner();
        let x = matrix(x, [rows, self.dims.obs + self.dims.goal], &plain);
        self.actor
            .valid()
            .mean_action(x)
            .mul_scalar(self.config.max_u)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 actions")
    }

    /// log α as it stands, with its parameter id (the optimiser's state is keyed by it).
    pub(crate) fn log_alpha(&self) -> (u64, f32) {
        let p = &self.temperature.log_alpha;
        (p.id.val(), scalar(p.val()))
    }

    pub(crate) fn set_log_alpha(&mut self, id: u64, value: f32) {
        let mut p = Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(vec![value], [1]),
            &self.device,
        ));
        p.id = ParamId::from(id);
        self.temperature = Temperature { log_alpha: p };
    }
}

impl Sac {
    /// Rebuilds a learner from a checkpoint's state (see [`crate::agent`] for the names).
    pub fn restore(state: AgentState, device: &Device) -> Result<Self, StateError> {
        check_normalizers(&state.obs_norm, &state.goal_norm, state.dims)?;
        let mut s = Self::new(state.config.clone(), state.dims, device, state.seed);
        let plain = s.device.clone().inner();
        let network = |network: &str| {
            let network = network.to_owned();
            move |source| StateError::Network { network, source }
        };
        s.actor = GaussianActor {
            body: s
                .actor
                .body
                .import(state.network("actor")?, &s.device)
                .map_err(network("actor"))?,
            log_std: s
                .actor
                .log_std
                .import(state.network("actor_log_std")?, &s.device)
                .map_err(network("actor's log-std head"))?,
        };
        let ensemble = |ensemble: Ensemble, prefix: &str, device: &Device| {
            let members = ensemble
                .members
                .into_iter()
                .enumerate()
                .map(|(k, m)| {
                    let name = format!("{prefix}{k}");
                    m.import(state.network(&name)?, device)
                        .map_err(network(&name))
                })
                .collect::<Result<_, StateError>>()?;
            Ok::<_, StateError>(Ensemble { members })
        };
        s.critics = ensemble(s.critics, "critic", &s.device.clone())?;
        s.target_critics = ensemble(s.target_critics, "target_critic", &plain)?;
        let log_alpha = state
            .vectors
            .get("log_alpha")
            .filter(|v| v.values.len() == 1)
            .ok_or_else(|| StateError::Missing("log_alpha (one value)".into()))?;
        s.set_log_alpha(log_alpha.id, log_alpha.values[0]);
        let restored = |name: &str, optim: ModuleOptimizer| {
            let bytes = burn::tensor::Bytes::from_bytes_vec(state.optimizer(name)?);
            optim.from_bytes(bytes).map_err(optimizer(name))
        };
        s.actor_optim = restored("actor", s.actor_optim)?;
        s.critic_optim = restored("critic", s.critic_optim)?;
        s.alpha_optim = restored("alpha", s.alpha_optim)?;
        s.obs_norm = state.obs_norm;
        s.goal_norm = state.goal_norm;
        s.updates = state.updates;
        Ok(s)
    }
}

impl Agent for Sac {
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
        Sac::update(self, batch)
    }

    fn policy(&self, version: u64, env_id: &str) -> pb::Policy {
        Sac::policy(self, version, env_id)
    }

    fn snapshot(&self) -> Result<AgentState, StateError> {
        let mut networks = BTreeMap::new();
        networks.insert("actor".to_owned(), self.actor.body.export());
        networks.insert("actor_log_std".to_owned(), self.actor.log_std.export());
        for (prefix, ensemble) in [
            ("critic", &self.critics),
            ("target_critic", &self.target_critics),
        ] {
            for (k, m) in ensemble.members.iter().enumerate() {
                networks.insert(format!("{prefix}{k}"), m.export());
            }
        }
        let (id, value) = self.log_alpha();
        let mut optimizers = BTreeMap::new();
        for (name, optim) in [
            ("actor", &self.actor_optim),
            ("critic", &self.critic_optim),
            ("alpha", &self.alpha_optim),
        ] {
            let bytes = optim.into_bytes().map_err(optimizer(name))?;
            optimizers.insert(name.to_owned(), bytes.to_vec());
        }
        Ok(AgentState {
            config: self.config.clone(),
            dims: self.dims,
            updates: self.updates,
            seed: self.seed,
            networks,
            vectors: [(
                "log_alpha".to_owned(),
                VectorParams {
                    id,
                    values: vec![value],
                },
            )]
            .into(),
            optimizers,
            obs_norm: self.obs_norm.clone(),
            goal_norm: self.goal_norm.clone(),
        })
    }
}
