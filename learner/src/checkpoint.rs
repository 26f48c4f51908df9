//! Checkpoints: an agent's networks, target networks, loose parameters, normalisers and
//! optimiser states ([`AgentState`]), written to a fresh folder and published by renaming,
//! every file covered by a digest that is checked before anything is read, so a crash never
//! leaves a torn checkpoint and damage is never resumed from.
//!
//! Layout (format 2): `DIR/checkpoint-<updates>/` holding
//! - `state.safetensors`: for each network (DDPG: `actor`, `critic`, `target_actor`,
//!   `target_critic`; SAC/TQC: see [`crate::agent`]) tensors `{network}.{i}.weight`
//!   `[inputs, outputs]` and `.bias` `[outputs]` (f32), loose parameters `{name}` (f32),
//!   `{obs,goal}_norm.{sum,sumsq}` `[dim]` and `.count` `[1]` (f64); metadata
//!   `checkpoint`, the JSON of [`Meta`] (with the hyper-parameters, so the algorithm);
//! - `{name}_optim.bin` for each of the algorithm's optimisers (DDPG: `actor`, `critic`;
//!   SAC/TQC also `alpha`): burn's records of the Adam states;
//! - `MANIFEST.json`, written last: the format and each file's size and SHA-256.
//!
//! `DIR/LATEST` names the newest folder, for other tools; a resume takes the newest folder
//! whose digests and contents check out, and says loudly which newer ones it passed over.

use std::collections::BTreeMap;
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use safetensors::SafeTensors;
use safetensors::tensor::{Dtype, TensorView};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::agent::{AgentState, VectorParams, optimizer_names};
use crate::batch::Dims;
use crate::config::LearnerConfig;
use crate::networks::LayerParams;
use crate::normalizer::Normalizer;

pub const FORMAT: u32 = 2;
/// Older checkpoints are removed once a newer one is published; this many are kept, so a
/// damaged newest one has one to fall back to.
const KEEP: usize = 2;
const PREFIX: &str = "checkpoint-";
const MANIFEST: &str = "MANIFEST.json";
const STATE: &str = "state.safetensors";

/// The file of the optimiser `name`.
fn optim_file(name: &str) -> String {
    format!("{name}_optim.bin")
}

#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub env_id: String,
    pub policy_version: u64,
    /// Training wall time before this checkpoint, so a resumed run's clock continues.
    pub elapsed_s: f64,
    pub state: AgentState,
}

/// What a checkpoint holds besides its tensors (the `checkpoint` metadata of
/// `state.safetensors`).
#[derive(Debug, Serialize, Deserialize)]
struct Meta {
    env_id: String,
    policy_version: u64,
    elapsed_s: f64,
    updates: u64,
    config: LearnerConfig,
    dims: Dims,
    /// Per network, each layer's burn parameter ids (weight, bias), which the Adam states
    /// are keyed by.
    ids: BTreeMap<String, Vec<(u64, u64)>>,
    /// Each loose parameter's burn id.
    #[serde(default)]
    vector_ids: BTreeMap<String, u64>,
    /// The agent's own seed (SAC's and TQC's noise).
    #[serde(default)]
    seed: u64,
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    format: u32,
    /// File name → (bytes, SHA-256 in hex).
    files: BTreeMap<String, (u64, String)>,
}

/// A checkpoint as loaded, with where it came from and what was passed over to reach it.
#[derive(Debug)]
pub struct Loaded {
    pub checkpoint: Checkpoint,
    pub path: PathBuf,
    /// Newer checkpoint folders that did not check out, each with its fault.
    pub skipped: Vec<(PathBuf, CheckpointError)>,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("checkpoint {path}: {problem}")]
    Damaged { path: PathBuf, problem: String },
    #[error(
        "checkpoint {path} has format {found}; this learner reads format {FORMAT} (older \
         formats carry no digests): resume it with the build that wrote it, or start a fresh \
         --run-dir"
    )]
    Format { path: PathBuf, found: u32 },
    #[error(
        "no checkpoint in {dir} checks out ({faults}); restore a good copy, or start a fresh \
         --run-dir"
    )]
    NoneGood { dir: PathBuf, faults: String },
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    }
}

fn damaged(path: &Path, problem: impl Into<String>) -> CheckpointError {
    CheckpointError::Damaged {
        path: path.to_owned(),
        problem: problem.into(),
    }
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut f = fs::File::create(path).map_err(io_err(path))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .map_err(io_err(path))
}

fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// One tensor to write: its name, shape, dtype and little-endian bytes.
struct Entry {
    name: String,
    shape: Vec<usize>,
    dtype: Dtype,
    bytes: Vec<u8>,
}

fn f32_entry(name: String, shape: Vec<usize>, values: &[f32]) -> Entry {
    Entry {
        name,
        shape,
        dtype: Dtype::F32,
        bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

fn f64_entry(name: String, values: &[f64]) -> Entry {
    Entry {
        name,
        shape: vec![values.len()],
        dtype: Dtype::F64,
        bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

/// The safetensors bytes of `ck`'s networks and normalisers, with its [`Meta`].
fn state_bytes(ck: &Checkpoint) -> Result<Vec<u8>, CheckpointError> {
    let s = &ck.state;
    let mut entries = Vec::new();
    let mut ids = BTreeMap::new();
    for (name, layers) in &s.networks {
        for (i, l) in layers.iter().enumerate() {
            let outputs = l.bias.len();
            let inputs = l.weight.len().checked_div(outputs).unwrap_or(0);
            entries.push(f32_entry(
                format!("{name}.{i}.weight"),
                vec![inputs, outputs],
                &l.weight,
            ));
            entries.push(f32_entry(
                format!("{name}.{i}.bias"),
                vec![outputs],
                &l.bias,
            ));
        }
        ids.insert(
            name.to_string(),
            layers.iter().map(|l| (l.weight_id, l.bias_id)).collect(),
        );
    }
    let mut vector_ids = BTreeMap::new();
    for (name, v) in &s.vectors {
        entries.push(f32_entry(name.clone(), vec![v.values.len()], &v.values));
        vector_ids.insert(name.clone(), v.id);
    }
    for (name, norm) in [("obs_norm", &s.obs_norm), ("goal_norm", &s.goal_norm)] {
        let (sum, sumsq, count) = norm.sums();
        entries.push(f64_entry(format!("{name}.sum"), sum));
        entries.push(f64_entry(format!("{name}.sumsq"), sumsq));
        entries.push(f64_entry(format!("{name}.count"), &[count]));
    }
    let meta = Meta {
        env_id: ck.env_id.clone(),
        policy_version: ck.policy_version,
        elapsed_s: ck.elapsed_s,
        updates: s.updates,
        config: s.config.clone(),
        dims: s.dims,
        ids,
        vector_ids,
        seed: s.seed,
    };
    let meta = serde_json::to_string(&meta).expect("the metadata serialises");
    let views = entries
        .iter()
        .map(|e| TensorView::new(e.dtype, e.shape.clone(), &e.bytes).map(|v| (e.name.as_str(), v)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| damaged(Path::new(STATE), e.to_string()))?;
    safetensors::serialize(views, Some([("checkpoint".to_owned(), meta)].into()))
        .map_err(|e| damaged(Path::new(STATE), e.to_string()))
}

/// Writes `ck` under `dir` and makes it the latest; returns its folder.
pub fn save(dir: &Path, ck: &Checkpoint) -> Result<PathBuf, CheckpointError> {
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let name = free_name(dir, ck.state.updates);
    let tmp = dir.join(format!(".{name}.tmp"));
    let _ = fs::remove_dir_all(&tmp);
    fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
    let state = state_bytes(ck)?;
    let mut manifest = Manifest {
        format: FORMAT,
        files: BTreeMap::new(),
    };
    let optimizers = ck
        .state
        .optimizers
        .iter()
        .map(|(name, bytes)| (optim_file(name), bytes.as_slice()));
    for (file, bytes) in std::iter::once((STATE.to_owned(), state.as_slice())).chain(optimizers) {
        write_synced(&tmp.join(&file), bytes)?;
        manifest
            .files
            .insert(file, (bytes.len() as u64, sha256(bytes)));
    }
    let manifest = serde_json::to_vec_pretty(&manifest).expect("the manifest serialises");
    write_synced(&tmp.join(MANIFEST), &manifest)?;
    let dest = dir.join(&name);
    fs::rename(&tmp, &dest).map_err(io_err(&dest))?;
    let latest_tmp = dir.join(".LATEST.tmp");
    write_synced(&latest_tmp, name.as_bytes())?;
    fs::rename(&latest_tmp, dir.join("LATEST")).map_err(io_err(dir))?;
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io_err(dir))?;
    prune(dir, &name);
    Ok(dest)
}

/// The folder name of a checkpoint after `updates` updates. One of the same count already
/// there (a stop right after an interval checkpoint, or right after a resume) stays until
/// the new one is in place and pruning takes it: the new one takes the next free name of
/// that count, which sorts after it.
fn free_name(dir: &Path, updates: u64) -> String {
    let base = format!("{PREFIX}{updates:012}");
    std::iter::once(base.clone())
        .chain((1..).map(|k| format!("{base}-{k:04}")))
        .find(|name| !dir.join(name).exists())
        .expect("an unbounded sequence of names has a free one")
}

/// Whether `dir` holds a checkpoint folder (good or not).
pub fn any(dir: &Path) -> bool {
    !folders(dir).is_empty()
}

/// The checkpoint folders under `dir`, newest first.
fn folders(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with(PREFIX))
        .collect();
    names.sort();
    names.reverse();
    names.into_iter().map(|n| dir.join(n)).collect()
}

/// The folders a resume may take, newest first: the one `LATEST` names and those before it
/// (a newer one beside it is another run's), or all where `LATEST` is missing.
fn candidates(dir: &Path) -> Vec<PathBuf> {
    let all = folders(dir);
    match fs::read_to_string(dir.join("LATEST")) {
        Ok(name) => {
            let latest = dir.join(name.trim());
            all.into_iter().filter(|f| *f <= latest).collect()
        }
        Err(_) => all,
    }
}

/// Removes all but the newest KEEP checkpoints (best effort).
fn prune(dir: &Path, latest: &str) {
    let latest = dir.join(latest);
    for old in folders(dir).into_iter().filter(|f| *f <= latest).skip(KEEP) {
        let _ = fs::remove_dir_all(old);
    }
}

/// The newest checkpoint under `dir` that checks out; None when there is none at all.
/// Newer folders that fail their digests or do not parse are passed over with an error
/// logged, and listed in [`Loaded::skipped`]; where every folder fails, the error lists
/// each one's fault.
pub fn load_latest(dir: &Path) -> Result<Option<Loaded>, CheckpointError> {
    let mut skipped = Vec::new();
    for folder in candidates(dir) {
        match load(&folder) {
            Ok(checkpoint) => {
                return Ok(Some(Loaded {
                    checkpoint,
                    path: folder,
                    skipped,
                }));
            }
            // A file that cannot be read for another reason than its absence says nothing
            // about the checkpoint: no fallback, and nothing set aside.
            Err(CheckpointError::Io { path, source })
                if source.kind() != io::ErrorKind::NotFound =>
            {
                return Err(CheckpointError::Io { path, source });
            }
            Err(e) => {
                tracing::error!(path = %folder.display(), error = %e, "learner checkpoint does not check out; trying the one before it");
                skipped.push((folder, e));
            }
        }
    }
    if skipped.is_empty() {
        return Ok(None);
    }
    Err(CheckpointError::NoneGood {
        dir: dir.to_owned(),
        faults: skipped
            .iter()
            .map(|(_, e)| e.to_string())
            .collect::<Vec<_>>()
            .join("; "),
    })
}

/// Renames checkpoint folders a resume passed over to `damaged-…`, so they are kept for a
/// look but never counted among the checkpoints kept.
pub fn set_aside(skipped: &[(PathBuf, CheckpointError)]) -> Result<(), CheckpointError> {
    for (folder, why) in skipped {
        let name = folder.file_name().unwrap_or_default().to_string_lossy();
        let aside = folder.with_file_name(format!("damaged-{name}"));
        fs::rename(folder, &aside).map_err(io_err(folder))?;
        tracing::error!(path = %folder.display(), moved_to = %aside.display(), error = %why, "a damaged learner checkpoint was passed over for the one before it");
    }
    Ok(())
}

/// Reads one checkpoint folder, checking its manifest's digests before parsing anything.
fn load(folder: &Path) -> Result<Checkpoint, CheckpointError> {
    let manifest_path = folder.join(MANIFEST);
    let text = match fs::read(&manifest_path) {
        Ok(t) => t,
        Err(e) if e.kind() == io::ErrorKind::NotFound && folder.join("state.json").exists() => {
            return Err(CheckpointError::Format {
                path: folder.to_owned(),
                found: 1,
            });
        }
        Err(e) => return Err(io_err(&manifest_path)(e)),
    };
    let manifest: Manifest = serde_json::from_slice(&text)
        .map_err(|e| damaged(&manifest_path, format!("unreadable manifest: {e}")))?;
    if manifest.format != FORMAT {
        return Err(CheckpointError::Format {
            path: folder.to_owned(),
            found: manifest.format,
        });
    }
    let read = |name: &str| -> Result<Vec<u8>, CheckpointError> {
        let path = folder.join(name);
        let (len, digest) = manifest
            .files
            .get(name)
            .ok_or_else(|| damaged(&manifest_path, format!("the manifest lists no {name}")))?;
        let bytes = fs::read(&path).map_err(io_err(&path))?;
        if bytes.len() as u64 != *len || sha256(&bytes) != *digest {
            return Err(damaged(
                &path,
                format!(
                    "{} bytes whose SHA-256 differs from the manifest's ({len} bytes, {digest})",
                    bytes.len()
                ),
            ));
        }
        Ok(bytes)
    };
    let (meta, mut state) =
        parse_state(&read(STATE)?).map_err(|p| damaged(&folder.join(STATE), p))?;
    // The algorithm (in the checked state) says which optimisers there must be.
    for name in optimizer_names(state.config.algo) {
        state
            .optimizers
            .insert((*name).to_owned(), read(&optim_file(name))?);
    }
    Ok(Checkpoint {
        env_id: meta.env_id,
        policy_version: meta.policy_version,
        elapsed_s: meta.elapsed_s,
        state,
    })
}

/// The networks and normalisers of a `state.safetensors` whose digest checked out.
fn parse_state(bytes: &[u8]) -> Result<(Meta, AgentState), String> {
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| e.to_string())?;
    let meta: Meta = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get("checkpoint"))
        .ok_or("no `checkpoint` metadata")
        .and_then(|m| serde_json::from_str(m).map_err(|_| "unreadable `checkpoint` metadata"))?;
    let tensors = SafeTensors::deserialize(bytes).map_err(|e| e.to_string())?;
    let values = |name: &str, dtype: Dtype| -> Result<Vec<u8>, String> {
        let t = tensors
            .tensor(name)
            .map_err(|_| format!("no tensor {name}"))?;
        if t.dtype() != dtype {
            return Err(format!("{name} is {:?}, not {dtype:?}", t.dtype()));
        }
        Ok(t.data().to_vec())
    };
    let f32s = |name: &str| -> Result<Vec<f32>, String> {
        Ok(values(name, Dtype::F32)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect())
    };
    let f64s = |name: &str| -> Result<Vec<f64>, String> {
        Ok(values(name, Dtype::F64)?
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect())
    };
    let network = |name: &str| -> Result<Vec<LayerParams>, String> {
        let ids = meta
            .ids
            .get(name)
            .ok_or_else(|| format!("no parameter ids for {name}"))?;
        ids.iter()
            .enumerate()
            .map(|(i, &(weight_id, bias_id))| {
                Ok(LayerParams {
                    weight_id,
                    weight: f32s(&format!("{name}.{i}.weight"))?,
                    bias_id,
                    bias: f32s(&format!("{name}.{i}.bias"))?,
                })
            })
            .collect()
    };
    let c = &meta.config;
    let normalizer = |name: &str, dim: usize| -> Result<Normalizer, String> {
        let count = f64s(&format!("{name}.count"))?;
        let [count] = count[..] else {
            return Err(format!("{name}.count is not one value"));
        };
        Ok(
            Normalizer::new(dim, c.norm_eps, c.norm_clip, c.clip_obs).with_sums(
                f64s(&format!("{name}.sum"))?,
                f64s(&format!("{name}.sumsq"))?,
                count,
            ),
        )
    };
    let networks = meta
        .ids
        .keys()
        .map(|name| Ok((name.clone(), network(name)?)))
        .collect::<Result<_, String>>()?;
    let vectors = meta
        .vector_ids
        .iter()
        .map(|(name, &id)| {
            let values = f32s(name)?;
            Ok((name.clone(), VectorParams { id, values }))
        })
        .collect::<Result<_, String>>()?;
    let state = AgentState {
        config: meta.config.clone(),
        dims: meta.dims,
        updates: meta.updates,
        seed: meta.seed,
        networks,
        vectors,
        optimizers: BTreeMap::new(),
        obs_norm: normalizer("obs_norm", meta.dims.obs)?,
        goal_norm: normalizer("goal_norm", meta.dims.goal)?,
    };
    Ok((meta, state))
}
