//! Checkpoints: networks, target networks, normalisers and both Adam states, written to a
//! fresh folder and published by renaming, so a crash never leaves a torn checkpoint.
//!
//! Layout (format 1): `DIR/checkpoint-<updates>/{state.json, actor_optim.bin,
//! critic_optim.bin}` and `DIR/LATEST` naming the newest folder.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::ddpg::DdpgState;

pub const FORMAT: u32 = 1;
/// Older checkpoints are removed once a newer one is published; this many are kept.
const KEEP: usize = 2;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub format: u32,
    pub env_id: String,
    pub policy_version: u64,
    /// Training wall time before this checkpoint, so a resumed run's clock continues.
    pub elapsed_s: f64,
    pub state: DdpgState,
    #[serde(skip)]
    pub actor_optim: Vec<u8>,
    #[serde(skip)]
    pub critic_optim: Vec<u8>,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("checkpoint {path}: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("checkpoint {path} has format {found}; this learner reads format {FORMAT}")]
    Format { path: PathBuf, found: u32 },
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    }
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut f = fs::File::create(path).map_err(io_err(path))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .map_err(io_err(path))
}

/// Writes `ck` under `dir` and makes it the latest; returns its folder.
pub fn save(dir: &Path, ck: &Checkpoint) -> Result<PathBuf, CheckpointError> {
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let name = format!("checkpoint-{:012}", ck.state.updates);
    let tmp = dir.join(format!(".{name}.tmp"));
    let _ = fs::remove_dir_all(&tmp);
    fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
    let json = serde_json::to_vec(ck).map_err(|source| CheckpointError::Json {
        path: tmp.clone(),
        source,
    })?;
    write_synced(&tmp.join("state.json"), &json)?;
    write_synced(&tmp.join("actor_optim.bin"), &ck.actor_optim)?;
    write_synced(&tmp.join("critic_optim.bin"), &ck.critic_optim)?;
    let dest = dir.join(&name);
    let _ = fs::remove_dir_all(&dest);
    fs::rename(&tmp, &dest).map_err(io_err(&dest))?;
    let latest_tmp = dir.join(".LATEST.tmp");
    write_synced(&latest_tmp, name.as_bytes())?;
    fs::rename(&latest_tmp, dir.join("LATEST")).map_err(io_err(dir))?;
    prune(dir, &name);
    Ok(dest)
}

/// Removes all but the newest KEEP checkpoints (best effort).
fn prune(dir: &Path, latest: &str) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("checkpoint-") && n.as_str() <= latest)
        .collect();
    names.sort();
    let excess = names.len().saturating_sub(KEEP);
    for n in &names[..excess] {
        let _ = fs::remove_dir_all(dir.join(n));
    }
}

/// The latest checkpoint under `dir`, if there is one.
pub fn load_latest(dir: &Path) -> Result<Option<Checkpoint>, CheckpointError> {
    let latest = dir.join("LATEST");
    let name = match fs::read_to_string(&latest) {
        Ok(n) => n,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(&latest)(e)),
    };
    let folder = dir.join(name.trim());
    let state = folder.join("state.json");
    let text = fs::read(&state).map_err(io_err(&state))?;
    let mut ck: Checkpoint =
        serde_json::from_slice(&text).map_err(|source| CheckpointError::Json {
            path: state.clone(),
            source,
        })?;
    if ck.format != FORMAT {
        return Err(CheckpointError::Format {
            path: state,
            found: ck.format,
        });
    }
    let read = |f: &str| fs::read(folder.join(f)).map_err(io_err(&folder));
    ck.actor_optim = read("actor_optim.bin")?;
    ck.critic_optim = read("critic_optim.bin")?;
    Ok(Some(ck))
}
