//! Checkpoints: one **safetensors** file per model.
//!
//! Tensors are named as in [`ModelConfig::parameter_shapes`] (`trunk.0.weight` `[out, in]`,
//! …), little-endian `f32`. The header's `__metadata__` carries `format` =
//! `"tessera-learn-mtp"`, `format_version` = `"1"`, `features` (the input width) and
//! `config` (the [`ModelConfig`] as JSON), so a reader needs nothing but the file; any
//! safetensors reader (Python's `safetensors.numpy.load_file`, for one) opens it. Written
//! atomically: a hidden temporary name in the same directory, then a rename.

use std::collections::HashMap;
use std::path::Path;

use candle_core::Device;

use crate::LearnError;
use crate::features::FEATURES;
use crate::model::{ModelConfig, MtpModel};

/// The `format` metadata value.
pub const FORMAT: &str = "tessera-learn-mtp";
/// The `format_version` metadata value.
pub const FORMAT_VERSION: &str = "1";

/// Writes `model` to `path` (replacing it atomically).
pub fn save(model: &MtpModel, path: &Path) -> Result<(), LearnError> {
    let config = serde_json::to_string(&model.config()).expect("a ModelConfig serialises");
    let meta = HashMap::from([
        ("format".to_owned(), FORMAT.to_owned()),
        ("format_version".to_owned(), FORMAT_VERSION.to_owned()),
        ("features".to_owned(), FEATURES.to_string()),
        ("config".to_owned(), config),
    ]);
    let tensors: Vec<(&str, candle_core::Tensor)> =
        model.params().iter().map(|(n, v)| (*n, v.as_tensor().clone())).collect();
    let name = path.file_name().ok_or_else(|| LearnError::CheckpointPath { path: path.to_owned() })?;
    let tmp = path.with_file_name(format!(".{}.inprogress", name.to_string_lossy()));
    let io = |e| LearnError::CheckpointIo { path: path.to_owned(), source: e };
    safetensors::serialize_to_file(tensors, Some(meta), &tmp)
        .map_err(|e| LearnError::Checkpoint { path: path.to_owned(), problem: e.to_string() })?;
    std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)?;
    Ok(())
}

/// Reads a model from `path`, checking the format, the input width, every tensor's shape and
/// that every weight is finite.
pub fn load(path: &Path) -> Result<MtpModel, LearnError> {
    let bad = |problem: String| LearnError::Checkpoint { path: path.to_owned(), problem };
    let bytes =
        std::fs::read(path).map_err(|e| LearnError::CheckpointIo { path: path.to_owned(), source: e })?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| bad(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let get = |k: &str| meta.get(k).map(String::as_str);
    if get("format") != Some(FORMAT) || get("format_version") != Some(FORMAT_VERSION) {
        return Err(bad(format!(
            "not a {FORMAT} v{FORMAT_VERSION} checkpoint (format {:?}, version {:?})",
            get("format"),
            get("format_version")
        )));
    }
    if get("features") != Some(FEATURES.to_string().as_str()) {
        return Err(bad(format!("input width {:?}, this build reads {FEATURES}", get("features"))));
    }
    let config: ModelConfig = serde_json::from_str(get("config").unwrap_or(""))
        .map_err(|e| bad(format!("config metadata: {e}")))?;
    let mut tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
    MtpModel::from_tensors(config, |name| tensors.remove(name)).map_err(|e| bad(e.to_string()))
}
