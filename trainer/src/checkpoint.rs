//! Checkpoints: one safetensors file holding every tensor of a run (networks, targets, Adam
//! moments, the replay buffer) and, in its metadata, the JSON state (counters, generator
//! positions, lanes, the config). Written atomically: a temporary file, fsync, rename.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::Path;

use anyhow::{Context, bail};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

/// The metadata key of the JSON state.
const STATE_KEY: &str = "uavdc.state";

/// Named float tensors (flattened values and shape).
pub type Tensors = BTreeMap<String, (Vec<f32>, Vec<usize>)>;

/// Writes `tensors` and `state` to `path` atomically.
pub fn write(path: &Path, tensors: &Tensors, state: &str) -> anyhow::Result<()> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .iter()
        .map(|(k, (v, shape))| {
            (
                k.clone(),
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                shape.clone(),
            )
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(k, b, shape)| Ok((k.as_str(), TensorView::new(Dtype::F32, shape.clone(), b)?)))
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let meta = HashMap::from([(STATE_KEY.to_owned(), state.to_owned())]);
    let buffer = safetensors::serialize(views, Some(meta))?;
    write_atomic(path, &buffer)
}

/// Writes `data` to `path` through a temporary file in the same folder, fsynced, then renamed.
pub fn write_atomic(path: &Path, data: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("file"),
        std::process::id()
    ));
    {
        let mut f = std::fs::File::create(&tmp)
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        f.write_all(data)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot move {} to {}", tmp.display(), path.display()))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Appends `line` and a newline to `path` (created if missing), fsynced: the log files a run
/// keeps a line per event in (`invocations.jsonl`, `selection.jsonl`).
pub fn append_line(path: &Path, line: &str) -> anyhow::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    writeln!(f, "{line}")?;
    f.sync_all()?;
    Ok(())
}

/// Reads a checkpoint: its tensors and its JSON state.
pub fn read(path: &Path) -> anyhow::Result<(Tensors, String)> {
    let buffer = std::fs::read(path)
        .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    let (_, meta) = SafeTensors::read_metadata(&buffer)
        .with_context(|| format!("{} is not a safetensors file", path.display()))?;
    let state = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(STATE_KEY))
        .with_context(|| {
            format!(
                "{} is not a uavdc checkpoint (no {STATE_KEY} metadata)",
                path.display()
            )
        })?
        .clone();
    let st = SafeTensors::deserialize(&buffer)?;
    let mut out = Tensors::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            bail!(
                "{}: tensor {name} is {:?}, expected F32",
                path.display(),
                view.dtype()
            );
        }
        let v = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.insert(name, (v, view.shape().to_vec()));
    }
    Ok((out, state))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_leaves_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("uavdc-ckpt-{}", std::process::id()));
        let path = dir.join("c.safetensors");
        let mut t = Tensors::new();
        t.insert("a".into(), (vec![1.0, -2.5, 3.25], vec![3]));
        t.insert("b".into(), (vec![0.0; 6], vec![2, 3]));
        write(&path, &t, "{\"x\":1}").unwrap();
        write(&path, &t, "{\"x\":2}").unwrap();
        let (back, state) = read(&path).unwrap();
        assert_eq!(back, t);
        assert_eq!(state, "{\"x\":2}");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["c.safetensors"]);
        std::fs::remove_dir_all(dir).unwrap();
    }
}
