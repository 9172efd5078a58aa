//! safetensors encoding of a [`ParamSet`]: deterministic bytes (sorted header keys, also
//! of the metadata) and strict loading (every name and shape must match).

use candle_core::{Device, Tensor};

use super::ParamSet;
use crate::RlError;

impl ParamSet {
    /// safetensors encoding (f32, little endian) of all parameters, with `meta` as metadata.
    /// Deterministic: the same parameters and metadata always give the same bytes (the
    /// header's JSON keys are sorted).
    pub fn to_safetensors(
        &self,
        meta: Option<std::collections::HashMap<String, String>>,
    ) -> Result<Vec<u8>, RlError> {
        let mut blobs = Vec::with_capacity(self.vars.len());
        for v in &self.vars {
            let data = v.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
            blobs.push((v.dims().to_vec(), bytes));
        }
        let views = self
            .names
            .iter()
            .zip(&blobs)
            .map(|(n, (shape, bytes))| {
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                    .map(|v| (n.clone(), v))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| RlError::Weights(e.to_string()))?;
        // Without metadata the bytes are already deterministic (tensors sorted by name, the
        // header's fields in declaration order); the metadata map is a `HashMap`, whose
        // iteration order changes from run to run, so it is spliced in with sorted keys.
        let bytes = safetensors::tensor::serialize(views, None)
            .map_err(|e| RlError::Weights(e.to_string()))?;
        match meta {
            Some(meta) if !meta.is_empty() => with_sorted_metadata(&bytes, meta),
            _ => Ok(bytes),
        }
    }

    /// Overwrite all parameters from safetensors bytes; every name and shape must match.
    pub fn load_safetensors(&self, bytes: &[u8]) -> Result<(), RlError> {
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| RlError::Weights(e.to_string()))?;
        if st.names().len() != self.names.len() {
            return Err(RlError::Weights(format!(
                "expected {} tensors, got {}",
                self.names.len(),
                st.names().len()
            )));
        }
        for (name, var) in self.names.iter().zip(&self.vars) {
            let view = st
                .tensor(name)
                .map_err(|e| RlError::Weights(format!("{name}: {e}")))?;
            if view.dtype() != safetensors::Dtype::F32 || view.shape() != var.dims() {
                return Err(RlError::Weights(format!(
                    "{name}: expected f32 {:?}, got {:?} {:?}",
                    var.dims(),
                    view.dtype(),
                    view.shape()
                )));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            var.set(&Tensor::from_vec(data, var.dims(), &Device::Cpu)?)?;
        }
        Ok(())
    }
}

/// Rewrite a metadata-free safetensors file with `meta` as its `__metadata__`, every JSON
/// object of the header with sorted keys (8-byte aligned with trailing spaces, as the crate
/// writes it). The tensor data is copied unchanged.
fn with_sorted_metadata(
    bytes: &[u8],
    meta: std::collections::HashMap<String, String>,
) -> Result<Vec<u8>, RlError> {
    use serde_json::{Map, Value};
    let bad = |e: String| RlError::Weights(format!("safetensors header: {e}"));
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or_else(|| bad("too short".into()))?;
    let n = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|e| bad(e.to_string()))?;
    let header = bytes.get(8..8 + n).ok_or_else(|| bad("truncated".into()))?;
    let mut tensors: Map<String, Value> =
        serde_json::from_slice(header).map_err(|e| bad(e.to_string()))?;
    // Insert in sorted order, so the result is sorted whether serde_json's map is a BTreeMap
    // or (feature `preserve_order`) insertion-ordered.
    let mut meta: Vec<(String, String)> = meta.into_iter().collect();
    meta.sort();
    let meta: Map<String, Value> = meta
        .into_iter()
        .map(|(k, v)| (k, Value::String(v)))
        .collect();
    let mut names: Vec<String> = tensors.keys().cloned().collect();
    names.sort();
    let mut out = Map::new();
    out.insert("__metadata__".into(), Value::Object(meta));
    for name in names {
        let info = tensors.remove(&name).unwrap_or(Value::Null);
        let info = match info {
            Value::Object(o) => {
                let mut keys: Vec<(String, Value)> = o.into_iter().collect();
                keys.sort_by(|a, b| a.0.cmp(&b.0));
                Value::Object(keys.into_iter().collect())
            }
            other => other,
        };
        out.insert(name, info);
    }
    let mut head = serde_json::to_vec(&Value::Object(out)).map_err(|e| bad(e.to_string()))?;
    head.resize(head.len().next_multiple_of(8), b' ');
    let mut file = Vec::with_capacity(8 + head.len() + bytes.len() - 8 - n);
    file.extend_from_slice(&(head.len() as u64).to_le_bytes());
    file.extend_from_slice(&head);
    file.extend_from_slice(&bytes[8 + n..]);
    Ok(file)
}

/// safetensors metadata of a file (empty if none); the tests read it back.
#[cfg(test)]
pub fn safetensors_metadata(
    bytes: &[u8],
) -> Result<std::collections::HashMap<String, String>, RlError> {
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)
        .map_err(|e| RlError::Weights(e.to_string()))?;
    Ok(meta.metadata().clone().unwrap_or_default())
}
