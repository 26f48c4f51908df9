//! A trained policy as one safetensors file, for use outside this system: `ker-actor
//! evaluate`, numpy or torch (the `safetensors` package) load it.
//!
//! It holds exactly what the policy service sends the actors (`pb::Policy`), so an
//! exported policy acts as the actors' copy of the same version does. Layout, format
//! `ker-policy/2`, all tensors f32:
//! - `obs.mean`, `obs.std` `[obs_dim]`, `goal.mean`, `goal.std` `[goal_dim]`: the
//!   normalisers (std already floored); normalised inputs are clipped to ±`obs_clip`,
//!   ±`goal_clip`;
//! - `layers.{i}.weight` `[inputs, outputs]` (x @ W, as burn's Linear keeps it) and
//!   `layers.{i}.bias` `[outputs]`, for i in 0..`layers`, each followed by the
//!   activation named in `activations`;
//! - actions are `max_action` · the last layer's output: the deterministic policy, which
//!   evaluation runs;
//! - SAC and TQC only: `log_std.weight` `[hidden, action_dim]` and `log_std.bias`
//!   `[action_dim]`, the log standard deviation head on the last hidden layer's output,
//!   clamped to [`log_std_min`, `log_std_max`]: sampling max_action · tanh(m + σ·ε), m the
//!   last layer's output before its tanh, is how the training actors explore with it.
//!
//! Metadata (strings): `format`, `algorithm` (ddpg, sac, tqc), `env_id`, `obs_dim`,
//! `goal_dim`, `action_dim`, `layers`, `activations` (comma-separated: relu, tanh,
//! identity), `obs_clip`, `goal_clip`, `max_action`, `policy_version`, `updates`; SAC and
//! TQC add `log_std_min`, `log_std_max`. Format `ker-policy/1` (no `algorithm`) is DDPG's.
//!
//! The `safetensors` crate is the one burn's own store uses; it is called directly
//! because the file also holds the normalisers and the metadata, which are not part of a
//! burn module.

use std::collections::HashMap;
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use ker_proto::v1 as pb;
use safetensors::tensor::{Dtype, TensorView};

use crate::agent;
use crate::batch::Dims;
use crate::checkpoint::{self, CheckpointError};
use crate::ddpg::StateError;

pub const FORMAT: &str = "ker-policy/2";

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("the policy has no {0}")]
    Missing(&'static str),
    #[error("the policy's {field} has {found} values, expected {expected}")]
    Shape {
        field: String,
        found: usize,
        expected: usize,
    },
    #[error("cannot serialise the policy: {0}")]
    Serialize(#[from] safetensors::SafeTensorError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error(
        "no checkpoint in {0} (give the run's checkpoints folder, RUN/checkpoints, or the run folder)"
    )]
    NoCheckpoint(PathBuf),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("the checkpoint does not restore: {0}")]
    Restore(#[from] StateError),
}

/// One tensor's name, shape and f32 values.
struct Entry {
    name: String,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl Entry {
    fn new(name: String, shape: Vec<usize>, values: &[f32]) -> Result<Self, ExportError> {
        let expected = shape.iter().product();
        if values.len() != expected {
            return Err(ExportError::Shape {
                field: name,
                found: values.len(),
                expected,
            });
        }
        Ok(Self {
            name,
            shape,
            bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        })
    }
}

fn algorithm_name(a: pb::Algorithm) -> &'static str {
    match a {
        pb::Algorithm::Ddpg => "ddpg",
        pb::Algorithm::Sac => "sac",
        pb::Algorithm::Tqc => "tqc",
    }
}

fn activation_name(a: i32) -> &'static str {
    match pb::Activation::try_from(a) {
        Ok(pb::Activation::Relu) => "relu",
        Ok(pb::Activation::Tanh) => "tanh",
        _ => "identity",
    }
}

/// The safetensors bytes of `policy`, a policy for a task of `dims`.
pub fn to_safetensors(policy: &pb::Policy, dims: Dims) -> Result<Vec<u8>, ExportError> {
    let obs = policy.obs.as_ref().ok_or(ExportError::Missing("obs"))?;
    let goal = policy.goal.as_ref().ok_or(ExportError::Missing("goal"))?;
    if policy.layers.is_empty() {
        return Err(ExportError::Missing("layers"));
    }
    let mut entries = vec![
        Entry::new("obs.mean".into(), vec![dims.obs], &obs.mean)?,
        Entry::new("obs.std".into(), vec![dims.obs], &obs.std)?,
        Entry::new("goal.mean".into(), vec![dims.goal], &goal.mean)?,
        Entry::new("goal.std".into(), vec![dims.goal], &goal.std)?,
    ];
    let mut inputs = dims.obs + dims.goal;
    for (i, l) in policy.layers.iter().enumerate() {
        let outputs = l.outputs as usize;
        if l.inputs as usize != inputs {
            return Err(ExportError::Shape {
                field: format!("layers.{i}.inputs"),
                found: l.inputs as usize,
                expected: inputs,
            });
        }
        entries.push(Entry::new(
            format!("layers.{i}.weight"),
            vec![inputs, outputs],
            &l.weight,
        )?);
        entries.push(Entry::new(
            format!("layers.{i}.bias"),
            vec![outputs],
            &l.bias,
        )?);
        inputs = outputs;
    }
    if inputs != dims.action {
        return Err(ExportError::Shape {
            field: "the last layer's outputs".into(),
            found: inputs,
            expected: dims.action,
        });
    }
    let activations: Vec<&str> = policy
        .layers
        .iter()
        .map(|l| activation_name(l.activation))
        .collect();
    let algorithm = policy.algorithm();
    let mut metadata = HashMap::from([
        ("format".to_owned(), FORMAT.to_owned()),
        ("algorithm".to_owned(), algorithm_name(algorithm).to_owned()),
        ("env_id".to_owned(), policy.env_id.clone()),
        ("obs_dim".to_owned(), dims.obs.to_string()),
        ("goal_dim".to_owned(), dims.goal.to_string()),
        ("action_dim".to_owned(), dims.action.to_string()),
        ("layers".to_owned(), policy.layers.len().to_string()),
        ("activations".to_owned(), activations.join(",")),
        ("obs_clip".to_owned(), obs.clip.to_string()),
        ("goal_clip".to_owned(), goal.clip.to_string()),
        ("max_action".to_owned(), policy.max_action.to_string()),
        ("policy_version".to_owned(), policy.version.to_string()),
        ("updates".to_owned(), policy.updates.to_string()),
    ]);
    if algorithm != pb::Algorithm::Ddpg {
        let head = policy
            .log_std
            .as_ref()
            .ok_or(ExportError::Missing("log_std head"))?;
        let hidden = policy.layers[policy.layers.len() - 1].inputs as usize;
        if head.inputs as usize != hidden || head.outputs as usize != dims.action {
            return Err(ExportError::Shape {
                field: "log_std's inputs x outputs".into(),
                found: (head.inputs * head.outputs) as usize,
                expected: hidden * dims.action,
            });
        }
        entries.push(Entry::new(
            "log_std.weight".into(),
            vec![hidden, dims.action],
            &head.weight,
        )?);
        entries.push(Entry::new(
            "log_std.bias".into(),
            vec![dims.action],
            &head.bias,
        )?);
        metadata.insert("log_std_min".into(), policy.log_std_min.to_string());
        metadata.insert("log_std_max".into(), policy.log_std_max.to_string());
    }
    let views = entries
        .iter()
        .map(|e| {
            TensorView::new(Dtype::F32, e.shape.clone(), &e.bytes).map(|v| (e.name.as_str(), v))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(safetensors::serialize(views, Some(metadata))?)
}

/// Writes `policy` to `path` through a synced temporary file and a rename, so a reader
/// (or a crash) never sees half a file.
pub fn write(path: &Path, policy: &pb::Policy, dims: Dims) -> Result<(), ExportError> {
    let bytes = to_safetensors(policy, dims)?;
    let io_err = |path: &Path| {
        let path = path.to_owned();
        move |source| ExportError::Io { path, source }
    };
    let tmp = path.with_extension("safetensors.tmp");
    let mut f = fs::File::create(&tmp).map_err(io_err(&tmp))?;
    f.write_all(&bytes)
        .and_then(|_| f.sync_all())
        .map_err(io_err(&tmp))?;
    fs::rename(&tmp, path).map_err(io_err(path))
}

/// Exports the latest checkpoint under `dir`, a checkpoints folder or a run folder that
/// holds one, to `out`; returns the policy written.
pub fn from_checkpoint(dir: &Path, out: &Path) -> Result<pb::Policy, ExportError> {
    let nested = dir.join("checkpoints");
    let dir = if nested.join("LATEST").exists() {
        nested.as_path()
    } else {
        dir
    };
    let ck = checkpoint::load_latest(dir)?
        .ok_or_else(|| ExportError::NoCheckpoint(dir.into()))?
        .checkpoint;
    let dims = ck.state.dims;
    let agent = agent::restore(ck.state, &burn::prelude::Device::flex())?;
    let policy = agent.policy(ck.policy_version, &ck.env_id);
    write(out, &policy, dims)?;
    Ok(policy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::SafeTensors;

    fn policy() -> pb::Policy {
        let norm = |n: usize, clip| pb::Normalizer {
            mean: (0..n).map(|i| i as f32).collect(),
            std: vec![0.5; n],
            clip,
        };
        let layer = |i: u32, o: u32, a: pb::Activation| pb::Layer {
            inputs: i,
            outputs: o,
            weight: (0..i * o).map(|k| k as f32 * 0.01).collect(),
            bias: vec![0.25; o as usize],
            activation: a as i32,
        };
        pb::Policy {
            version: 7,
            env_id: "FetchPush-v4".into(),
            obs: Some(norm(3, 5.0)),
            goal: Some(norm(2, 4.0)),
            layers: vec![
                layer(5, 4, pb::Activation::Relu),
                layer(4, 2, pb::Activation::Tanh),
            ],
            max_action: 1.0,
            updates: 280,
            ..Default::default()
        }
    }

    const DIMS: Dims = Dims {
        obs: 3,
        goal: 2,
        action: 2,
    };

    #[test]
    fn the_file_holds_every_tensor_in_its_shape_and_the_metadata() {
        let p = policy();
        let bytes = to_safetensors(&p, DIMS).unwrap();
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let m = meta.metadata().as_ref().unwrap();
        assert_eq!(m["format"], FORMAT);
        assert_eq!(m["env_id"], "FetchPush-v4");
        assert_eq!(m["activations"], "relu,tanh");
        assert_eq!(
            (m["obs_clip"].as_str(), m["goal_clip"].as_str()),
            ("5", "4")
        );
        assert_eq!(m["policy_version"], "7");
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let w = st.tensor("layers.0.weight").unwrap();
        assert_eq!(w.shape(), [5, 4]);
        let first: Vec<f32> = w
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(first, p.layers[0].weight);
        assert_eq!(st.tensor("layers.1.bias").unwrap().shape(), [2]);
        assert_eq!(st.tensor("goal.std").unwrap().shape(), [2]);
        assert_eq!(st.len(), 8);
    }

    #[test]
    fn a_policy_that_does_not_fit_its_dims_is_refused_naming_the_part() {
        let mut p = policy();
        p.layers[1].bias.pop();
        let e = to_safetensors(&p, DIMS).unwrap_err().to_string();
        assert!(e.contains("layers.1.bias"), "{e}");
        let e = to_safetensors(&policy(), Dims { action: 3, ..DIMS })
            .unwrap_err()
            .to_string();
        assert!(e.contains("last layer"), "{e}");
        let e = to_safetensors(
            &pb::Policy {
                obs: None,
                ..policy()
            },
            DIMS,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("obs"), "{e}");
    }

    #[test]
    fn write_replaces_the_file_whole() {
        let dir = std::env::temp_dir().join(format!("ker-export-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("policy.safetensors");
        write(&path, &policy(), DIMS).unwrap();
        write(
            &path,
            &pb::Policy {
                version: 8,
                ..policy()
            },
            DIMS,
        )
        .unwrap();
        let bytes = fs::read(&path).unwrap();
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        assert_eq!(meta.metadata().as_ref().unwrap()["policy_version"], "8");
        assert_eq!(
            fs::read_dir(&dir).unwrap().count(),
            1,
            "no temporary file left"
        );
        fs::remove_dir_all(&dir).unwrap();
    }
}
