//! The learner's hyper-parameters in one struct. Defaults are OpenAI baselines' DDPG+HER
//! for Fetch, as the ITER paper used them (`docs/DESIGN.md` §5); a TOML file and the CLI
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

    fn table(&self) -> toml::Table {
        toml::Table::try_from(self).expect("the config serialises to a table")
    }

    /// Each field whose value differs in `other`, as `key = ours (other: theirs)`.
    pub fn differences(&self, other: &Self) -> Vec<String> {
        let (ours, theirs) = (self.table(), other.table());
        ours.iter()
            .filter(|(key, value)| theirs.get(*key) != Some(*value))
            .map(|(key, value)| {
                format!("{key} = {} (asked: {})", shown(value), shown(&theirs[key]))
            })
            .collect()
    }

    /// Applies `key=value` overrides, values in TOML syntax.
    pub fn with_overrides(&self, pairs: &[String]) -> Result<Self, OverrideError> {
        let mut table = self.table();
        for pair in pairs {
            let (key, value) = pair
                .split_once('=')
                .ok_or_else(|| OverrideError::Syntax(pair.clone()))?;
            let key = key.trim();
            if !table.contains_key(key) {
                let fields: Vec<&str> = table.keys().map(String::as_str).collect();
                return Err(OverrideError::UnknownKey {
                    key: key.to_owned(),
                    fields: fields.join(", "),
                });
            }
            let parsed: toml::Table = format!("v = {value}")
                .parse()
                .map_err(|_| OverrideError::Syntax(pair.clone()))?;
            table.insert(key.to_owned(), parsed["v"].clone());
        }
        table
            .try_into()
            .map_err(|e: toml::de::Error| OverrideError::Value(e.message().to_owned()))
    }
}

/// A field's value as its user wrote it: an f32 field's value (widened to f64 by TOML)
/// in f32's shortest form, so that 0.98 does not read 0.9800000190734863.
fn shown(value: &toml::Value) -> String {
    match value.as_float() {
        Some(f) if (f as f32) as f64 == f => (f as f32).to_string(),
        _ => value.to_string(),
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OverrideError {
    #[error("{0:?} is not KEY=VALUE with a TOML value (e.g. gamma=0.95)")]
    Syntax(String),
    #[error("unknown hyper-parameter {key:?}; the fields are {fields}")]
    UnknownKey { key: String, fields: String },
    #[error("{0}")]
    Value(String),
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

    #[test]
    fn differences_name_each_changed_field() {
        let asked = DdpgConfig {
            gamma: 0.9,
            hidden: 64,
            ..DdpgConfig::default()
        };
        assert_eq!(
            DdpgConfig::default().differences(&asked),
            vec!["gamma = 0.98 (asked: 0.9)", "hidden = 256 (asked: 64)"]
        );
        assert!(asked.differences(&asked.clone()).is_empty());
    }

    #[test]
    fn cli_overrides_name_fields_and_check_types() {
        let c = DdpgConfig::default()
            .with_overrides(&["batch_size=1280".into(), "polyak = 0.9".into()])
            .unwrap();
        assert_eq!((c.batch_size, c.polyak, c.gamma), (1280, 0.9, 0.98));
        let unknown = DdpgConfig::default()
            .with_overrides(&["batchsize=1".into()])
            .unwrap_err();
        assert!(
            matches!(&unknown, OverrideError::UnknownKey { fields, .. } if fields.contains("batch_size"))
        );
        assert!(
            DdpgConfig::default()
                .with_overrides(&["gamma".into()])
                .is_err()
        );
        assert!(
            DdpgConfig::default()
                .with_overrides(&["batch_size=\"big\"".into()])
                .is_err()
        );
    }
}
