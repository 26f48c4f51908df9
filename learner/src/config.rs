//! The learner's hyper-parameters in one struct. Defaults are OpenAI baselines' DDPG+HER
//! for Fetch, as the ITER paper used them (`shared/DESIGN.md` §5); a TOML file and the CLI
//! override them.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdpgConfig {
    /// Hidden layers of the actor and the critic (baselines: 3).
    pub layers: usize,
    /// Units per hidden layer (baselines: 256).
    pub hidden: usize,
    /// Adam learning rate of the actor (baselines: 1e-3).
    pub actor_lr: f64,
    /// Adam learning rate of the critic (baselines: 1e-3).
    pub critic_lr: f64,
    /// Adam's epsilon (TensorFlow's, which baselines used: 1e-8; burn's default is 1e-5).
    pub adam_epsilon: f32,
    /// Target networks move as target ← polyak·target + (1 − polyak)·main (baselines: 0.95).
    pub polyak: f32,
    /// Updates between target-network moves (baselines: once per cycle of 40 batches).
    pub target_every: u64,
    /// Discount (baselines: 0.98).
    pub gamma: f32,
    /// Targets are clipped to [−clip_return, 0] (baselines: 1 / (1 − γ) = 50).
    pub clip_return: f32,
    /// Weight of the L2 penalty on the actor's (normalised) actions (baselines: 1.0).
    pub action_l2: f32,
    /// Actions are tanh · max_u (Fetch: 1).
    pub max_u: f32,
    /// Raw observations and goals are clipped to ±clip_obs before normalising (baselines: 200).
    pub clip_obs: f32,
    /// Normalised inputs are clipped to ±norm_clip (baselines: 5).
    pub norm_clip: f32,
    /// Floor of the normaliser's standard deviation (baselines: 0.01).
    pub norm_eps: f32,
    /// Transitions per batch before GER (baselines: 256).
    pub batch_size: u32,
    /// Updates between policy publications to the actors (one baselines cycle: 40).
    pub publish_every: u64,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        Self {
            layers: 3,
            hidden: 256,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            adam_epsilon: 1e-8,
            polyak: 0.95,
            target_every: 40,
            gamma: 0.98,
            clip_return: 50.0,
            action_l2: 1.0,
            max_u: 1.0,
            clip_obs: 200.0,
            norm_clip: 5.0,
            norm_eps: 0.01,
            batch_size: 256,
            publish_every: 40,
        }
    }
}

impl DdpgConfig {
    /// Reads a TOML file of overrides (any subset of the fields).
    pub fn from_toml(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_overrides_only_what_it_names() {
        let c = DdpgConfig::from_toml("gamma = 0.9\nhidden = 64\n").unwrap();
        assert_eq!((c.gamma, c.hidden, c.polyak), (0.9, 64, 0.95));
        let err = DdpgConfig::from_toml("gama = 0.9").unwrap_err().to_string();
        assert!(err.contains("gama"), "{err}");
    }
}
