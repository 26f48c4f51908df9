//! The learner's hyper-parameters in one struct. Each algorithm has its defaults
//! ([`LearnerConfig::defaults`]): DDPG's are OpenAI baselines' DDPG+HER for Fetch, as the
//! ITER paper used them (`docs/DESIGN.md` §5); SAC's and TQC's are Stable-Baselines3's,
//! with rl-baselines3-zoo's settings for the Fetch tasks where the zoo sets them. A TOML
//! file and the CLI override them.

use serde::{Deserialize, Serialize};

/// The training step a learner runs (`--algo`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// DDPG (Lillicrap et al. 2016) as baselines' HER runs it: a deterministic actor.
    #[default]
    Ddpg,
    /// Soft actor-critic (Haarnoja et al. 2018) with automatic entropy tuning: a squashed
    /// Gaussian actor and twin critics.
    Sac,
    /// Truncated quantile critics (Kuznetsov et al. 2020): SAC's actor over an ensemble of
    /// distributional critics whose top quantiles are dropped from the target.
    Tqc,
}

impl Algo {
    pub fn name(self) -> &'static str {
        match self {
            Algo::Ddpg => "ddpg",
            Algo::Sac => "sac",
            Algo::Tqc => "tqc",
        }
    }
}

/// Fields marked "SAC/TQC" or "TQC" are read only by those algorithms; those marked "DDPG"
/// only by DDPG. SAC and TQC share the rest at DDPG's values where only baselines is named
/// as the source: the normalisers (which the zoo's Fetch settings do without), the networks'
/// and the batch's sizes (the zoo's are larger: see [`LearnerConfig::defaults`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    /// The training step (DDPG for checkpoints written before SAC and TQC existed).
    pub algo: Algo,
    /// Hidden layers of the actor and the critic (baselines: 3).
    pub layers: usize,
    /// Units per hidden layer (baselines: 256).
    pub hidden: usize,
    /// Adam learning rate of the actor (baselines and the zoo's Fetch SAC/TQC: 1e-3).
    pub actor_lr: f64,
    /// Adam learning rate of the critic (baselines and the zoo's Fetch SAC/TQC: 1e-3).
    pub critic_lr: f64,
    /// Adam's epsilon (TensorFlow's, which baselines used, and PyTorch's, which SB3 uses:
    /// 1e-8; burn's default is 1e-5).
    pub adam_epsilon: f32,
    /// Target networks move as target ← polyak·target + (1 − polyak)·main (baselines: 0.95;
    /// SB3's SAC/TQC: τ = 1 − polyak, the zoo's Fetch settings τ = 0.05).
    pub polyak: f32,
    /// Updates between target-network moves (baselines: once per cycle of 40 batches; SB3's
    /// SAC/TQC: every update).
    pub target_every: u64,
    /// Discount (baselines: 0.98; the zoo's Fetch settings for SAC/TQC: 0.95).
    pub gamma: f32,
    /// DDPG: targets are clipped to [−clip_return, 0] (baselines: 1 / (1 − γ) = 50). SAC and
    /// TQC do not clip (SB3 does not): their targets carry the entropy bonus.
    pub clip_return: f32,
    /// DDPG: weight of the L2 penalty on the actor's (normalised) actions (baselines: 1.0).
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
    /// SAC/TQC: the entropy coefficient α at the start (SB3's `ent_coef="auto"`: 1.0).
    pub initial_alpha: f32,
    /// SAC/TQC: Adam learning rate of log α (SB3: the learning rate of the networks).
    pub alpha_lr: f64,
    /// SAC/TQC: the target entropy per action dimension; α is tuned so the policy's entropy
    /// tracks target_entropy_per_dim · action_dim (SB3's default −dim(A): −1).
    pub target_entropy_per_dim: f32,
    /// SAC/TQC: the actor's log standard deviations are clamped to [log_std_min,
    /// log_std_max] (SB3: −20, 2).
    pub log_std_min: f32,
    /// SAC/TQC: the upper clamp of the actor's log standard deviations (SB3: 2).
    pub log_std_max: f32,
    /// SAC/TQC: critics in the ensemble (SAC: 2, the twin critics; TQC: the zoo's Fetch
    /// settings use 2, the TQC paper 5).
    pub critics: usize,
    /// TQC: quantiles each critic outputs (sb3-contrib and the TQC paper: 25).
    pub quantiles: usize,
    /// TQC: the top quantiles dropped per critic from the pooled target (sb3-contrib's
    /// default, which the zoo's Fetch settings keep: 2; the TQC paper sets it per task).
    pub drop_quantiles: usize,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self::defaults(Algo::Ddpg)
    }
}

impl LearnerConfig {
    /// Every hyper-parameter's default for `algo`.
    pub fn defaults(algo: Algo) -> Self {
        let ddpg = Self {
            algo: Algo::Ddpg,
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
            initial_alpha: 1.0,
            alpha_lr: 1e-3,
            target_entropy_per_dim: -1.0,
            log_std_min: -20.0,
            log_std_max: 2.0,
            critics: 2,
            quantiles: 25,
            drop_quantiles: 2,
        };
        match algo {
            Algo::Ddpg => ddpg,
            // The zoo's Fetch settings (hyperparams/tqc.yml, her.yml): γ 0.95, τ 0.05,
            // learning rate 1e-3, targets moved every update. Its [512, 512, 512] networks
            // and 2,048-transition batches are left to --set: on two cores the 256-unit
            // networks of DDPG are what a run can afford.
            Algo::Sac | Algo::Tqc => Self {
                algo,
                gamma: 0.95,
                target_every: 1,
                ..ddpg
            },
        }
    }

    /// Reads a TOML file of overrides (any subset of the fields) over the defaults of the
    /// algorithm that `algo` names, else the file's own `algo`, else DDPG; a file whose
    /// `algo` is not `algo` is refused.
    pub fn from_toml(text: &str, algo: Option<Algo>) -> Result<Self, ConfigError> {
        let table: toml::Table = text.parse().map_err(ConfigError::Toml)?;
        let named: Option<Algo> = match table.get("algo") {
            Some(v) => Some(v.clone().try_into().map_err(ConfigError::Toml)?),
            None => None,
        };
        let algo = match (algo, named) {
            (Some(a), Some(b)) if a != b => {
                return Err(ConfigError::OtherAlgo {
                    asked: a.name(),
                    file: b.name(),
                });
            }
            (a, b) => a.or(b).unwrap_or_default(),
        };
        let mut merged = Self::defaults(algo).table();
        merged.extend(table);
        merged.try_into().map_err(ConfigError::Toml)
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

    /// The first setting no training step can run with, named with the fix.
    pub fn check(&self) -> Result<(), InvalidConfig> {
        let refuse = |why: &str| Err(InvalidConfig(why.to_owned()));
        if self.batch_size == 0 || self.publish_every == 0 || self.target_every == 0 {
            return refuse("batch_size, publish_every and target_every must be positive");
        }
        if self.layers == 0 || self.hidden == 0 {
            return refuse("layers and hidden must be at least 1");
        }
        let floats = [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("adam_epsilon", self.adam_epsilon.into()),
            ("polyak", self.polyak.into()),
            ("gamma", self.gamma.into()),
            ("clip_return", self.clip_return.into()),
            ("action_l2", self.action_l2.into()),
            ("max_u", self.max_u.into()),
            ("clip_obs", self.clip_obs.into()),
            ("norm_clip", self.norm_clip.into()),
            ("norm_eps", self.norm_eps.into()),
            ("initial_alpha", self.initial_alpha.into()),
            ("alpha_lr", self.alpha_lr),
            ("target_entropy_per_dim", self.target_entropy_per_dim.into()),
            ("log_std_min", self.log_std_min.into()),
            ("log_std_max", self.log_std_max.into()),
        ];
        // Every one, read or not: a checkpoint records the whole config, and JSON has no
        // infinity or NaN (a run whose checkpoints could not be read back would be lost).
        if let Some((name, v)) = floats.iter().find(|(_, v)| !v.is_finite()) {
            return Err(InvalidConfig(format!(
                "{name} must be a finite number, not {v} (a large one, e.g. 1e9, bounds nothing)"
            )));
        }
        let value = |name: &str| floats.iter().find(|(n, _)| *n == name).map_or(0.0, |f| f.1);
        let mut positive = vec![
            "actor_lr",
            "critic_lr",
            "adam_epsilon",
            "max_u",
            "clip_obs",
            "norm_clip",
            "norm_eps",
        ];
        if self.algo == Algo::Ddpg {
            positive.push("clip_return");
        } else {
            positive.extend(["initial_alpha", "alpha_lr"]);
        }
        if let Some(name) = positive.iter().find(|n| value(n) <= 0.0) {
            return Err(InvalidConfig(format!(
                "{name} must be positive, not {}",
                value(name)
            )));
        }
        if let Some(name) = ["polyak", "gamma"]
            .iter()
            .find(|n| !(0.0..=1.0).contains(&value(n)))
        {
            return Err(InvalidConfig(format!(
                "{name} must be within [0, 1], not {}",
                value(name)
            )));
        }
        if self.action_l2 < 0.0 {
            return refuse("action_l2 must not be negative (0: no penalty)");
        }
        if self.algo == Algo::Ddpg {
            return Ok(());
        }
        if self.critics == 0 {
            return refuse("critics must be at least 1");
        }
        if self.algo == Algo::Tqc && (self.quantiles == 0 || self.drop_quantiles >= self.quantiles)
        {
            return refuse("drop_quantiles must be below quantiles, so that a target is left");
        }
        if self.log_std_min > self.log_std_max {
            return refuse("log_std_min must not be above log_std_max");
        }
        Ok(())
    }

    /// Applies `key=value` overrides, values in TOML syntax.
    pub fn with_overrides(&self, pairs: &[String]) -> Result<Self, OverrideError> {
        let mut table = self.table();
        for pair in pairs {
            let (key, value) = pair
                .split_once('=')
                .ok_or_else(|| OverrideError::Syntax(pair.clone()))?;
            let key = key.trim();
            if key == "algo" {
                return Err(OverrideError::Algo);
            }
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
#[error("{0}")]
pub struct InvalidConfig(String);

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error(transparent)]
    Toml(toml::de::Error),
    #[error("--algo {asked} was given, but the file is for algo = \"{file}\"; drop one")]
    OtherAlgo {
        asked: &'static str,
        file: &'static str,
    },
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OverrideError {
    #[error("{0:?} is not KEY=VALUE with a TOML value (e.g. gamma=0.95)")]
    Syntax(String),
    #[error("unknown hyper-parameter {key:?}; the fields are {fields}")]
    UnknownKey { key: String, fields: String },
    /// `--set` changes one field over the chosen algorithm's defaults; the algorithm itself
    /// picks those defaults, so it is chosen only where they are read.
    #[error("algo cannot be --set (it picks the defaults the rest is set over): use --algo")]
    Algo,
    #[error("{0}")]
    Value(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_overrides_only_what_it_names() {
        let c = LearnerConfig::from_toml("gamma = 0.9\nhidden = 64\n", None).unwrap();
        assert_eq!((c.gamma, c.hidden, c.polyak), (0.9, 64, 0.95));
        let err = LearnerConfig::from_toml("gama = 0.9", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("gama"), "{err}");
    }

    #[test]
    fn a_file_takes_the_defaults_of_its_algorithm_and_refuses_another() {
        let sac = LearnerConfig::from_toml("algo = \"sac\"\nhidden = 64\n", None).unwrap();
        assert_eq!((sac.algo, sac.gamma, sac.hidden), (Algo::Sac, 0.95, 64));
        let tqc = LearnerConfig::from_toml("critics = 5", Some(Algo::Tqc)).unwrap();
        assert_eq!((tqc.algo, tqc.target_every, tqc.critics), (Algo::Tqc, 1, 5));
        let resolved = toml::to_string(&tqc).unwrap();
        assert_eq!(LearnerConfig::from_toml(&resolved, None).unwrap(), tqc);
        let err = LearnerConfig::from_toml(&resolved, Some(Algo::Sac)).unwrap_err();
        assert!(
            matches!(
                err,
                ConfigError::OtherAlgo {
                    asked: "sac",
                    file: "tqc"
                }
            ),
            "{err}"
        );
    }

    /// `base` with the override `bad` fails its check with a message that holds `fix`.
    fn assert_refused(base: &LearnerConfig, bad: &str, fix: &str) {
        let c = base.with_overrides(&[bad.into()]).unwrap();
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains(fix), "{bad}: {e}");
    }

    #[test]
    fn settings_no_step_can_run_with_are_refused() {
        let tqc = LearnerConfig::defaults(Algo::Tqc);
        assert_eq!(tqc.check(), Ok(()));
        for (bad, fix) in [
            ("drop_quantiles=25", "below quantiles"),
            ("critics=0", "at least 1"),
            ("log_std_min=3.0", "log_std_min"),
            ("initial_alpha=0.0", "initial_alpha must be positive"),
            ("alpha_lr=-1e-3", "alpha_lr must be positive"),
            ("target_every=0", "must be positive"),
            ("log_std_max=inf", "log_std_max must be a finite number"),
        ] {
            assert_refused(&tqc, bad, fix);
        }
        // DDPG reads none of SAC's and TQC's fields.
        let ddpg = LearnerConfig::default().with_overrides(&["critics=0".into()]);
        assert_eq!(ddpg.unwrap().check(), Ok(()));
    }

    #[test]
    fn values_that_would_make_nan_panic_or_unreadable_checkpoints_are_refused() {
        let ddpg = LearnerConfig::default();
        assert_eq!(ddpg.check(), Ok(()));
        for (bad, fix) in [
            // Written as JSON null into every checkpoint: none could be read back.
            (
                "clip_return=inf",
                "clip_return must be a finite number, not inf",
            ),
            ("gamma=nan", "gamma must be a finite number"),
            // f32::clamp panics on a negative bound; a zero divides.
            ("clip_obs=-1.0", "clip_obs must be positive, not -1"),
            ("norm_clip=0.0", "norm_clip must be positive"),
            ("norm_eps=0.0", "norm_eps must be positive"),
            ("max_u=0.0", "max_u must be positive"),
            ("actor_lr=0.0", "actor_lr must be positive"),
            ("clip_return=-5.0", "clip_return must be positive"),
            ("polyak=1.5", "polyak must be within [0, 1], not 1.5"),
            ("gamma=-0.1", "gamma must be within [0, 1]"),
            ("action_l2=-1.0", "action_l2 must not be negative"),
            ("layers=0", "layers and hidden must be at least 1"),
            // Not read by DDPG, but written into its checkpoints too.
            ("initial_alpha=nan", "initial_alpha must be a finite number"),
        ] {
            assert_refused(&ddpg, bad, fix);
        }
        // DDPG does not read α's settings, so it takes them as they are.
        let c = ddpg.with_overrides(&["initial_alpha=0.0".into()]).unwrap();
        assert_eq!(c.check(), Ok(()));
    }

    #[test]
    fn differences_name_each_changed_field() {
        let asked = LearnerConfig {
            gamma: 0.9,
            hidden: 64,
            ..LearnerConfig::default()
        };
        assert_eq!(
            LearnerConfig::default().differences(&asked),
            vec!["gamma = 0.98 (asked: 0.9)", "hidden = 256 (asked: 64)"]
        );
        assert!(asked.differences(&asked.clone()).is_empty());
    }

    #[test]
    fn cli_overrides_name_fields_and_check_types() {
        let c = LearnerConfig::default()
            .with_overrides(&["batch_size=1280".into(), "polyak = 0.9".into()])
            .unwrap();
        assert_eq!((c.batch_size, c.polyak, c.gamma), (1280, 0.9, 0.98));
        let unknown = LearnerConfig::default()
            .with_overrides(&["batchsize=1".into()])
            .unwrap_err();
        assert!(
            matches!(&unknown, OverrideError::UnknownKey { fields, .. } if fields.contains("batch_size"))
        );
        assert!(
            LearnerConfig::default()
                .with_overrides(&["gamma".into()])
                .is_err()
        );
        assert!(
            LearnerConfig::default()
                .with_overrides(&["batch_size=\"big\"".into()])
                .is_err()
        );
    }

    #[test]
    fn the_algorithm_is_not_set_over_another_ones_defaults() {
        let err = LearnerConfig::default()
            .with_overrides(&["algo=\"sac\"".into()])
            .unwrap_err();
        assert_eq!(err, OverrideError::Algo);
        assert!(err.to_string().contains("--algo"), "{err}");
    }
}
