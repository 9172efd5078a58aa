//! Checkpoint helpers: flat f32 state as safetensors, `counters.json`, atomic directory swap.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::RlError;
use crate::config::Algo;

/// The counters' file in a checkpoint directory.
pub const COUNTERS_FILE: &str = "counters.json";

/// Counters every learner checkpoint carries; a run ([`crate::training::Training`]) adds
/// `episodes` and `wall_s`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    pub algo: String,
    pub updates: u64,
    /// Transitions inserted over the learner's life.
    pub inserted: u64,
    #[serde(default)]
    pub episodes: u64,
    /// Seconds trained over the run's life.
    #[serde(default)]
    pub wall_s: f64,
}

/// Where the checkpoint of `path` may be, best first: a run directory's `checkpoint/`, its
/// `checkpoint.old/` (a crash in the middle of the swap in [`atomic_dir`] leaves only that
/// one), or `path` itself when it is a checkpoint directory. The one resume rule of
/// `uavirs train --resume`, `uavirs eval --checkpoint`, `learner serve --resume` and Python.
pub fn candidates(path: &Path) -> Vec<std::path::PathBuf> {
    [
        path.join(crate::run_dir::CHECKPOINT_DIR),
        path.join(crate::run_dir::CHECKPOINT_OLD_DIR),
        path.to_path_buf(),
    ]
    .into_iter()
    .filter(|d| d.join(COUNTERS_FILE).is_file())
    .collect()
}

/// The best of [`candidates`], or `path` itself when there is none (its load then says why).
pub fn locate(path: &Path) -> std::path::PathBuf {
    candidates(path)
        .into_iter()
        .next()
        .unwrap_or_else(|| path.to_path_buf())
}

pub fn write_counters(dir: &Path, algo: Algo, updates: u64, inserted: u64) -> Result<(), RlError> {
    let path = dir.join(COUNTERS_FILE);
    // Keep the run's counters a trainer already wrote into this directory.
    let run = read_counters(dir).unwrap_or_default();
    let c = Counters {
        algo: algo.name().to_string(),
        updates,
        inserted,
        episodes: run.episodes,
        wall_s: run.wall_s,
    };
    write_json(&path, &c)
}

pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), RlError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| RlError::Checkpoint {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    std::fs::write(path, text)?;
    Ok(())
}

pub fn read_counters(dir: &Path) -> Result<Counters, RlError> {
    let path = dir.join(COUNTERS_FILE);
    let text = std::fs::read_to_string(&path)?;
    serde_json::from_str(&text).map_err(|e| RlError::Checkpoint {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// Named flat f32 vectors → safetensors bytes (1-D tensors).
pub fn flat_to_safetensors(items: &[(&str, Vec<f32>)]) -> Result<Vec<u8>, RlError> {
    let blobs: Vec<(String, Vec<usize>, Vec<u8>)> = items
        .iter()
        .map(|(n, v)| {
            let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            (n.to_string(), vec![v.len()], bytes)
        })
        .collect();
    let views = blobs
        .iter()
        .map(|(n, shape, bytes)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map(|v| (n.clone(), v))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| RlError::Weights(e.to_string()))?;
    safetensors::tensor::serialize(views, None).map_err(|e| RlError::Weights(e.to_string()))
}

pub fn flat_from_safetensors(bytes: &[u8]) -> Result<Vec<(String, Vec<f32>)>, RlError> {
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| RlError::Weights(e.to_string()))?;
    let mut out = Vec::new();
    for name in st.names() {
        let view = st
            .tensor(name)
            .map_err(|e| RlError::Weights(e.to_string()))?;
        let v = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.push((name.to_string(), v));
    }
    Ok(out)
}

/// Writes a checkpoint atomically: `fill` writes into `<dir>.tmp`, which is checked (every
/// f32 of its safetensors files finite), fsynced, and then replaces `dir`; the previous
/// checkpoint is `<dir>.old` while the swap is under way, so a crash at any point leaves
/// `dir` or `<dir>.old` complete ([`candidates`] accepts both). A non-finite state is
/// discarded ([`RlError::NonFinite`]) and never replaces the last checkpoint.
pub fn atomic_dir(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<(), RlError>,
) -> Result<(), RlError> {
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    fill(&tmp)?;
    if let Some(file) = nonfinite_file(&tmp)? {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        return Err(RlError::NonFinite(file));
    }
    // On disk before the renames make it the checkpoint: otherwise a power loss can leave a
    // renamed directory of empty files, and the old checkpoint already gone.
    sync_tree(&tmp)?;
    let old = dir.with_extension("old");
    if dir.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        std::fs::rename(dir, &old).map_err(io(dir))?;
    }
    std::fs::rename(&tmp, dir).map_err(io(&tmp))?;
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        sync_dir(parent)?;
    }
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RlError + '_ {
    move |e| RlError::File {
        path: path.display().to_string(),
        source: e,
    }
}

/// fsyncs every file directly in `dir`, then `dir` itself.
fn sync_tree(dir: &Path) -> Result<(), RlError> {
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        if path.is_file() {
            std::fs::File::open(&path)
                .and_then(|f| f.sync_all())
                .map_err(io(&path))?;
        }
    }
    sync_dir(dir)
}

fn sync_dir(dir: &Path) -> Result<(), RlError> {
    std::fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(io(dir))
}

/// Whether every f32 tensor in safetensors `bytes` is finite. Other dtypes are not checked,
/// nor are bytes that are not safetensors at all (the random policy's weights are empty):
/// whoever loads them judges the format.
pub fn finite_safetensors(bytes: &[u8]) -> bool {
    let Ok(tensors) = safetensors::SafeTensors::deserialize(bytes) else {
        return true;
    };
    tensors.iter().all(|(_, t)| {
        t.dtype() != safetensors::Dtype::F32
            || t.data()
                .chunks_exact(4)
                .all(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite())
    })
}

/// The name of the first `*.safetensors` file directly in `dir` that holds a non-finite f32.
fn nonfinite_file(dir: &Path) -> Result<Option<String>, RlError> {
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        if path.extension().is_some_and(|e| e == "safetensors") {
            let bytes = std::fs::read(&path).map_err(io(&path))?;
            if !finite_safetensors(&bytes) {
                let name = path.file_name().unwrap_or_default().to_string_lossy();
                return Ok(Some(name.into_owned()));
            }
        }
    }
    Ok(None)
}
