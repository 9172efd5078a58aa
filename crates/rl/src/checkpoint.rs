//! Checkpoint helpers: flat f32 state as safetensors, `counters.json`, atomic directory swap.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::RlError;
use crate::config::Algo;

/// Counters every learner checkpoint carries; the trainer adds `episodes`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    pub algo: String,
    pub updates: u64,
    /// Transitions inserted over the learner's life.
    pub inserted: u64,
    #[serde(default)]
    pub episodes: u64,
}

/// Where the checkpoint of `path` may be, best first: a run directory's `checkpoint/`, its
/// `checkpoint.old/` (a crash in the middle of the swap in [`atomic_dir`] leaves only that
/// one), or `path` itself when it is a checkpoint directory. The one resume rule of
/// `uavirs train --resume`, `uavirs eval --checkpoint`, `learner serve --resume` and Python.
pub fn candidates(path: &Path) -> Vec<std::path::PathBuf> {
    [
        path.join("checkpoint"),
        path.join("checkpoint.old"),
        path.to_path_buf(),
    ]
    .into_iter()
    .filter(|d| d.join("counters.json").is_file())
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
    let path = dir.join("counters.json");
    // Keep an episode count a trainer already wrote into this directory.
    let episodes = read_counters(dir).map(|c| c.episodes).unwrap_or(0);
    let c = Counters {
        algo: algo.name().to_string(),
        updates,
        inserted,
        episodes,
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
    let path = dir.join("counters.json");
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

/// Write a checkpoint atomically: `fill` writes into `<dir>.tmp`, which then replaces `dir`.
pub fn atomic_dir(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<(), RlError>,
) -> Result<(), RlError> {
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp)?;
    fill(&tmp)?;
    let old = dir.with_extension("old");
    if dir.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old)?;
        }
        std::fs::rename(dir, &old)?;
    }
    std::fs::rename(&tmp, dir)?;
    if old.exists() {
        std::fs::remove_dir_all(&old)?;
    }
    Ok(())
}
