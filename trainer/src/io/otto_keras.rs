//! OTTO's Keras weight files: the dense layers of a Keras 2 `Model.save_weights` HDF5 file.
//!
//! OTTO (the reference implementation behind the paper's numbers) ships its pretrained value
//! networks as Keras 2.4 `save_weights` files (`zoo_model_*.h5`). Such a file holds only the
//! weights: the root attribute `layer_names` lists the model's layers in network order, each
//! layer is a group whose attribute `weight_names` lists its weights as paths relative to that
//! group, and a Dense layer's weights are `<layer>/<layer>/kernel:0` (shape `(inputs, outputs)`)
//! and `<layer>/<layer>/bias:0` (shape `(outputs,)`). Layers without weights (`Flatten`, and
//! anything else stateless) are listed with an empty `weight_names` and are skipped here. The
//! activations are not in the file: OTTO's networks use ReLU between layers and none after the
//! last.
//!
//! Layer order is the network's: `layer_names` where the file has it, else the numeric suffix
//! Keras gives layers of one kind (`dense`, `dense_1`, ..., `dense_10`, compared as numbers);
//! a layer's weights are those its `weight_names` lists, else the datasets below its group.
//! Everything read is checked — shapes chain from layer to layer, each bias matches its kernel,
//! values are `f32` or `f64` (narrowed to `f32`) and finite — and a malformed file is an error,
//! never a panic.
//!
//! The HDF5 format itself is decoded by the pure-Rust, read-only `hdf5-reader` crate (no C
//! library to install, bounds-checked against malformed input). The whole file is read into
//! memory first (OTTO's files are under 1 MB), so nothing is memory-mapped.

use std::path::Path;

use crate::error::{Context, Result, bail_format};
use hdf5_reader::{Datatype, Hdf5File, OpenOptions, group::Group};

/// One dense layer, y = x · kernel + bias: the policy writer's own type, so that what is read
/// here is written as it is.
pub type DenseLayer = super::policy_file::Dense;

/// The network of a Keras `save_weights` file, to be averaged over `symmetry` at decision time.
pub fn read_network(
    path: &Path,
    symmetry: plume_runtime::grid::Symmetry,
) -> Result<super::policy_file::Network> {
    Ok(super::policy_file::Network {
        layers: read_dense_layers(path)?,
        symmetry,
    })
}

/// The dense layers of a Keras `save_weights` HDF5 file, in network order.
pub fn read_dense_layers(path: &Path) -> Result<Vec<DenseLayer>> {
    let shown = path.display();
    let bytes = plume_host::fs::read_bounded(path)?;
    read_dense_layers_from_bytes(bytes)
        .with_context(|| format!("reading Keras weights from {shown}"))
}

/// The HDF5 format signature, at offset 0 or after a user block of 512, 1024, 2048, ... bytes.
const HDF5_SIGNATURE: [u8; 8] = *b"\x89HDF\r\n\x1a\n";

/// Decoded tensors larger than this are refused before they are allocated: a corrupt
/// dataspace must not make the reader try to allocate terabytes. OTTO's largest network is a
/// few MB.
const MAX_TENSOR_BYTES: usize = 1 << 30;

/// How deep [`find_weights`] looks below a layer group when the file has no `weight_names`
/// (Keras nests weights one group down); the bound also stops a hard-link cycle.
const MAX_WEIGHT_DEPTH: usize = 4;

fn read_dense_layers_from_bytes(bytes: Vec<u8>) -> Result<Vec<DenseLayer>> {
    if bytes.is_empty() {
        bail_format!("not an HDF5 file: the file is empty");
    }
    if !has_hdf5_signature(&bytes) {
        bail_format!("not an HDF5 file: no HDF5 signature at offset 0 or at a user-block boundary");
    }
    let len = bytes.len() as u64;
    let options = OpenOptions::default().with_max_read_bytes(MAX_TENSOR_BYTES);
    let file = Hdf5File::from_vec_with_options(bytes, options)
        .context("malformed or truncated HDF5 file: cannot read its superblock")?;
    // As libhdf5 does, refuse a file shorter than its superblock says it is.
    let superblock = file.superblock();
    let end = superblock
        .base_address
        .saturating_add(superblock.eof_address);
    if end > len {
        bail_format!("truncated HDF5 file: its superblock gives {end} bytes, the file has {len}");
    }
    let root = file
        .root_group()
        .context("malformed HDF5 file: cannot open the root group")?;

    let listed = layer_names(&root)?;
    let names = match &listed {
        Some(names) => names.clone(),
        None => {
            let (groups, _) = root
                .member_names()
                .context("malformed HDF5 file: cannot list the root group")?;
            groups
        }
    };
    let mut with_weights = Vec::new();
    for name in names {
        let group = root
            .group(&name)
            .with_context(|| format!("layer {name}: cannot open its group"))?;
        let weights = weight_paths(&group).with_context(|| format!("layer {name}"))?;
        if !weights.is_empty() {
            with_weights.push((name, weights));
        }
    }
    if listed.is_none() {
        with_weights = order_by_suffix(with_weights)?;
    }
    let raw = with_weights
        .iter()
        .map(|(name, weights)| read_layer(&file, name, weights))
        .collect::<Result<Vec<_>>>()?;
    assemble(raw)
}

fn has_hdf5_signature(bytes: &[u8]) -> bool {
    std::iter::once(0)
        .chain((9..usize::BITS).map(|k| 1usize << k))
        .take_while(|&offset| offset.saturating_add(HDF5_SIGNATURE.len()) <= bytes.len())
        .any(|offset| bytes[offset..offset + HDF5_SIGNATURE.len()] == HDF5_SIGNATURE)
}

/// The root attribute `layer_names`: the model's layers in network order, where the file has it.
fn layer_names(root: &Group) -> Result<Option<Vec<String>>> {
    let attributes = root
        .attributes()
        .context("malformed HDF5 file: cannot read the root group's attributes")?;
    attributes
        .iter()
        .find(|a| a.name == "layer_names")
        .map(|names| {
            names
                .read_strings()
                .context("the root attribute `layer_names` is not a list of strings")
        })
        .transpose()
}

/// Orders the layers of a file without `layer_names` by the number Keras appends to a
/// repeated layer name (`dense` is 0, `dense_2` is 2, `dense_10` is 10). Keras counts each kind
/// of layer apart, so the layers must share one stem (`dense`) and have distinct numbers.
fn order_by_suffix<T>(mut layers: Vec<(String, T)>) -> Result<Vec<(String, T)>> {
    if let Some((first, _)) = layers.first()
        && layers
            .iter()
            .any(|(n, _)| split_suffix(n).0 != split_suffix(first).0)
    {
        bail_format!(
            "no root attribute `layer_names`, and the layers {:?} are not named after one kind: \
             their order in the network is unknown",
            layers.iter().map(|(n, _)| n).collect::<Vec<_>>()
        );
    }
    layers.sort_by_key(|(n, _)| split_suffix(n).1);
    if layers
        .windows(2)
        .any(|w| split_suffix(&w[0].0).1 == split_suffix(&w[1].0).1)
    {
        bail_format!(
            "no root attribute `layer_names`, and two of the layers {:?} have the same number: \
             their order in the network is unknown",
            layers.iter().map(|(n, _)| n).collect::<Vec<_>>()
        );
    }
    Ok(layers)
}

/// A Keras layer name split into its stem and the number after it: `dense_12` is
/// (`dense`, 12), `dense` is (`dense`, 0).
fn split_suffix(name: &str) -> (&str, u64) {
    name.rsplit_once('_')
        .and_then(|(stem, digits)| {
            let all_digits = !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit());
            let number = if all_digits {
                digits.parse().ok()
            } else {
                None
            };
            number.map(|n| (stem, n))
        })
        .unwrap_or((name, 0))
}

/// The weights of a layer group as paths relative to it: its `weight_names` attribute, or
/// where the file has none, every dataset below the group.
fn weight_paths(group: &Group) -> Result<Vec<String>> {
    let attributes = group
        .attributes()
        .context("malformed HDF5 file: cannot read the group's attributes")?;
    match attributes.iter().find(|a| a.name == "weight_names") {
        // Keras writes `weight_names` of a layer without weights as an empty float64 array.
        Some(names) if names.num_elements().is_ok_and(|n| n == 0) => Ok(Vec::new()),
        Some(names) => names
            .read_strings()
            .context("the attribute `weight_names` is not a list of strings"),
        None => {
            let mut found = Vec::new();
            find_weights(group, "", 0, &mut found)?;
            Ok(found)
        }
    }
}

fn find_weights(group: &Group, prefix: &str, depth: usize, found: &mut Vec<String>) -> Result<()> {
    let (groups, datasets) = group
        .member_names()
        .context("malformed HDF5 file: cannot list a layer group")?;
    found.extend(datasets.into_iter().map(|d| format!("{prefix}{d}")));
    if depth < MAX_WEIGHT_DEPTH {
        for name in groups {
            let child = group
                .group(&name)
                .with_context(|| format!("cannot open the group {prefix}{name}"))?;
            find_weights(&child, &format!("{prefix}{name}/"), depth + 1, found)?;
        }
    }
    Ok(())
}

/// A tensor as read, before the checks between tensors.
#[derive(Debug)]
struct Tensor {
    shape: Vec<usize>,
    values: Vec<f32>,
}

/// One layer's kernel and bias, as read.
#[derive(Debug)]
struct RawLayer {
    name: String,
    kernel: Tensor,
    bias: Tensor,
}

/// What a weight is, from its name: `dense_3/kernel:0` is a kernel.
fn weight_kind(path: &str) -> &str {
    let base = path.rsplit('/').next().unwrap_or(path);
    base.split_once(':').map_or(base, |(kind, _)| kind)
}

/// Reads one layer's kernel and bias.
fn read_layer(file: &Hdf5File, name: &str, weights: &[String]) -> Result<RawLayer> {
    let (kernel, bias) = kernel_and_bias(name, weights)?;
    let read = |weight: &str| {
        read_tensor(file, &format!("/{name}/{weight}"))
            .with_context(|| format!("layer {name}: weight {weight}"))
    };
    Ok(RawLayer {
        name: name.to_owned(),
        kernel: read(kernel)?,
        bias: read(bias)?,
    })
}

/// Which of a layer's weights are its kernel and its bias; an error unless it has exactly
/// those two, as a Dense layer (with a bias) has.
fn kernel_and_bias<'a>(name: &str, weights: &'a [String]) -> Result<(&'a str, &'a str)> {
    let (mut kernel, mut bias) = (None, None);
    for weight in weights {
        let slot = match weight_kind(weight) {
            "kernel" => &mut kernel,
            "bias" => &mut bias,
            _ => bail_format!(
                "layer {name}: weight {weight} is neither a kernel nor a bias; only Dense layers \
                 are supported (its weights: {weights:?})"
            ),
        };
        if slot.replace(weight.as_str()).is_some() {
            bail_format!(
                "layer {name}: more than one weight of the kind of {weight} (its weights: {weights:?})"
            );
        }
    }
    let kernel =
        kernel.with_context(|| format!("layer {name}: no kernel (its weights: {weights:?})"))?;
    let bias = bias.with_context(|| format!("layer {name}: no bias (its weights: {weights:?})"))?;
    Ok((kernel, bias))
}

/// How many bytes a floating-point element takes, for the types this reader takes (f32, f64).
fn float_size(dtype: &Datatype) -> Result<u8> {
    match dtype {
        Datatype::FloatingPoint {
            size: size @ (4 | 8),
            ..
        } => Ok(*size),
        Datatype::FloatingPoint { size, .. } => {
            bail_format!(
                "{}-bit floats are not supported (f32 or f64 only)",
                u32::from(*size) * 8
            )
        }
        other => bail_format!("the values are not floating point (f32 or f64) but {other:?}"),
    }
}

fn read_tensor(file: &Hdf5File, path: &str) -> Result<Tensor> {
    let dataset = file
        .dataset(path)
        .context("missing or unreadable dataset")?;
    let size = float_size(dataset.dtype())?;
    let shape = dataset
        .shape()
        .iter()
        .map(|&d| usize::try_from(d).context("a dimension overflows usize"))
        .collect::<Result<Vec<_>>>()?;
    // Finiteness of f32 values is checked with the shapes, in `assemble`.
    let values: Vec<f32> = if size == 4 {
        let array = dataset
            .read_array::<f32>()
            .context("cannot read the values")?;
        // Row-major, as HDF5 stores it and as `DenseLayer` wants it.
        match array.as_slice() {
            Some(values) => values.to_vec(),
            None => array.iter().copied().collect(),
        }
    } else {
        let array = dataset
            .read_array::<f64>()
            .context("cannot read the values")?;
        check_finite(array.iter().copied())?;
        // Narrowing rounds to nearest; a finite f64 beyond f32's range becomes infinite.
        let narrowed: Vec<f32> = array.iter().map(|&v| v as f32).collect();
        check_finite(narrowed.iter().map(|&v| f64::from(v)))
            .context("an f64 value is out of f32's range")?;
        narrowed
    };
    Ok(Tensor { shape, values })
}

fn check_finite(values: impl Iterator<Item = f64>) -> Result<()> {
    let mut bad = values.enumerate().filter(|(_, v)| !v.is_finite());
    if let Some((index, value)) = bad.next() {
        bail_format!(
            "non-finite value {value} at flat index {index} ({} non-finite in all)",
            1 + bad.count()
        );
    }
    Ok(())
}

/// Checks the layers' shapes against each other and builds the dense layers.
fn assemble(raw: Vec<RawLayer>) -> Result<Vec<DenseLayer>> {
    if raw.is_empty() {
        bail_format!(
            "no dense layers: no layer has a kernel and a bias (expected a Keras 2 `save_weights` \
             file: layer groups holding `kernel:0` and `bias:0`)"
        );
    }
    let mut layers: Vec<DenseLayer> = Vec::with_capacity(raw.len());
    let mut previous: Option<(String, usize)> = None;
    for RawLayer { name, kernel, bias } in raw {
        let [inputs, outputs] = kernel.shape[..] else {
            bail_format!(
                "layer {name}: the kernel has shape {:?}, not (inputs, outputs)",
                kernel.shape
            );
        };
        if inputs == 0 || outputs == 0 {
            bail_format!("layer {name}: the kernel is empty ({inputs}x{outputs})");
        }
        if bias.shape != [outputs] {
            bail_format!(
                "layer {name}: the bias has shape {:?} but the kernel ({inputs}x{outputs}) has \
                 {outputs} outputs",
                bias.shape
            );
        }
        if inputs.checked_mul(outputs) != Some(kernel.values.len()) || bias.values.len() != outputs
        {
            bail_format!("layer {name}: the stored values do not fill the declared shapes");
        }
        if let Some((previous_name, previous_outputs)) = &previous
            && *previous_outputs != inputs
        {
            bail_format!(
                "layer {name}: the kernel takes {inputs} inputs but the layer before it, \
                 {previous_name}, has {previous_outputs} outputs"
            );
        }
        check_finite(kernel.values.iter().map(|&v| f64::from(v)))
            .with_context(|| format!("layer {name}: kernel"))?;
        check_finite(bias.values.iter().map(|&v| f64::from(v)))
            .with_context(|| format!("layer {name}: bias"))?;
        previous = Some((name, outputs));
        layers.push(DenseLayer {
            inputs,
            outputs,
            kernel: kernel.values,
            bias: bias.values,
        });
    }
    Ok(layers)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures/reference")
            .join(name)
    }

    fn zoo_file() -> PathBuf {
        fixture("otto-zoo/zoo_model_2_1_4.h5")
    }

    fn json(name: &str) -> serde_json::Value {
        let text = std::fs::read_to_string(fixture(name)).unwrap();
        serde_json::from_str(&text).unwrap()
    }

    /// A file of `bytes` in a fresh temporary directory.
    fn temp_file(bytes: &[u8]) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("weights.h5");
        std::fs::write(&path, bytes).unwrap();
        (dir, path)
    }

    /// The error of reading `bytes`, with its whole chain of context.
    fn error_of(bytes: &[u8]) -> String {
        let (_dir, path) = temp_file(bytes);
        match read_dense_layers(&path) {
            Ok(layers) => panic!("read {} layers from a broken file", layers.len()),
            Err(e) => e.report().to_string(),
        }
    }

    #[test]
    fn zoo_network_has_the_reference_shapes() {
        let layers = read_dense_layers(&zoo_file()).unwrap();
        let shapes: Vec<_> = layers.iter().map(|l| (l.inputs, l.outputs)).collect();
        assert_eq!(shapes, [(1369, 128), (128, 128), (128, 128), (128, 1)]);
        // The shapes OTTO reported for this network (fixtures/reference/otto/zoo_values.json).
        let reference = json("otto/zoo_values.json");
        let expected: Vec<(usize, usize, usize)> = reference["layer_shapes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| {
                let dim = |t: usize, i: usize| l[t][i].as_u64().unwrap() as usize;
                (dim(0, 0), dim(0, 1), dim(1, 0))
            })
            .collect();
        let got: Vec<_> = layers
            .iter()
            .map(|l| (l.inputs, l.outputs, l.bias.len()))
            .collect();
        assert_eq!(got, expected);
        for l in &layers {
            assert_eq!(l.kernel.len(), l.inputs * l.outputs);
        }
    }

    /// Values and sums against h5py's reading of the same file (`fixtures/scripts/zoo_digest.py`).
    #[test]
    fn zoo_network_matches_h5py() {
        let layers = read_dense_layers(&zoo_file()).unwrap();
        let digest = json("otto-zoo/zoo_model_2_1_4.digest.json");
        let expected = digest["layers"].as_array().unwrap();
        assert_eq!(layers.len(), expected.len());
        for (l, e) in layers.iter().zip(expected) {
            let name = e["name"].as_str().unwrap();
            let value = |key: &str| e[key].as_f64().unwrap();
            let shape = |key: &str| -> Vec<usize> {
                e[key]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|d| d.as_u64().unwrap() as usize)
                    .collect()
            };
            assert_eq!(shape("kernel_shape"), [l.inputs, l.outputs], "{name}");
            assert_eq!(shape("bias_shape"), [l.outputs], "{name}");
            // Exact: each digest value is an f32 written as the f64 it converts to.
            assert_eq!(
                f64::from(l.kernel[0]),
                value("kernel_first"),
                "{name} kernel[0, 0]"
            );
            assert_eq!(
                f64::from(*l.kernel.last().unwrap()),
                value("kernel_last"),
                "{name} kernel[-1, -1]"
            );
            assert_eq!(f64::from(l.bias[0]), value("bias_first"), "{name} bias[0]");
            assert_eq!(
                f64::from(*l.bias.last().unwrap()),
                value("bias_last"),
                "{name} bias[-1]"
            );
            let sum = |v: &[f32]| v.iter().map(|&x| f64::from(x)).sum::<f64>();
            for (got, key) in [(sum(&l.kernel), "kernel_sum"), (sum(&l.bias), "bias_sum")] {
                let want = value(key);
                assert!(
                    (got - want).abs() <= 1e-6 * want.abs(),
                    "{name} {key}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn layer_order_compares_suffixes_as_numbers() {
        let layers = |names: &[&str]| names.iter().map(|n| (n.to_string(), ())).collect();
        let ordered =
            order_by_suffix(layers(&["dense_10", "dense_2", "dense", "dense_1"])).unwrap();
        let ordered: Vec<_> = ordered.into_iter().map(|(n, ())| n).collect();
        assert_eq!(ordered, ["dense", "dense_1", "dense_2", "dense_10"]);
        let mixed = order_by_suffix(layers(&["dense", "output"]))
            .unwrap_err()
            .to_string();
        assert!(mixed.contains("not named after one kind"), "{mixed}");
        let twice = order_by_suffix(layers(&["dense_03", "dense_3"]))
            .unwrap_err()
            .to_string();
        assert!(twice.contains("the same number"), "{twice}");
        assert_eq!(split_suffix("dense_x1"), ("dense_x1", 0));
        assert_eq!(split_suffix("dense_"), ("dense_", 0));
        assert_eq!(split_suffix("my_dense_7"), ("my_dense", 7));
        assert_eq!(weight_kind("dense_108/kernel:0"), "kernel");
        assert_eq!(weight_kind("bias"), "bias");
    }

    /// The real file with its `layer_names` and `weight_names` attributes renamed away: the
    /// layers are found by their numeric suffixes and their weights by a search of the groups.
    #[test]
    fn files_without_name_lists_read_the_same() {
        let mut bytes = std::fs::read(zoo_file()).unwrap();
        for (from, to) in [
            (&b"layer_names"[..], &b"layer_namez"[..]),
            (b"weight_names", b"weight_namez"),
        ] {
            let mut renamed = 0;
            while let Some(at) = bytes.windows(from.len()).position(|w| w == from) {
                bytes[at..at + to.len()].copy_from_slice(to);
                renamed += 1;
            }
            assert!(renamed > 0);
        }
        let (_dir, path) = temp_file(&bytes);
        assert_eq!(
            read_dense_layers(&path).unwrap(),
            read_dense_layers(&zoo_file()).unwrap()
        );
    }

    #[test]
    fn truncated_files_are_errors() {
        let bytes = std::fs::read(zoo_file()).unwrap();
        for len in [8, 100, 4096, bytes.len() / 2, bytes.len() - 1] {
            let message = error_of(&bytes[..len]);
            assert!(message.contains("weights.h5"), "{len}: {message}");
            assert!(message.contains("truncated"), "{len}: {message}");
        }
    }

    #[test]
    fn non_hdf5_and_empty_files_are_errors() {
        let message = error_of(b"");
        assert!(message.contains("not an HDF5 file"), "{message}");
        let text = std::fs::read(fixture("otto/zoo_values.json")).unwrap();
        let message = error_of(&text);
        assert!(message.contains("not an HDF5 file"), "{message}");
        let missing = tempfile::tempdir().unwrap().path().join("absent.h5");
        assert!(read_dense_layers(&missing).is_err());
    }

    /// One byte in three of the file's first and last metadata blocks inverted in turn, and
    /// the file cut every 8 KiB: each copy reads as layers or as an error, never as a panic.
    /// (Every byte of every metadata block, and other values, were tried while writing this.)
    #[test]
    fn corrupted_copies_never_panic() {
        let bytes = std::fs::read(zoo_file()).unwrap();
        let metadata = (0..8192).chain(bytes.len() - 4096..bytes.len()).step_by(3);
        let mut errors = 0;
        for at in metadata {
            let mut copy = bytes.clone();
            copy[at] = !copy[at];
            errors += usize::from(read_dense_layers_from_bytes(copy).is_err());
        }
        for len in (0..bytes.len()).step_by(8192) {
            assert!(
                read_dense_layers_from_bytes(bytes[..len].to_vec()).is_err(),
                "cut at {len}"
            );
        }
        assert!(errors > 0);
    }

    /// A NaN written over the first kernel value of the real file is refused, with the layer.
    #[test]
    fn non_finite_weights_are_errors() {
        let mut bytes = std::fs::read(zoo_file()).unwrap();
        let first = read_dense_layers(&zoo_file()).unwrap()[0].kernel[0].to_le_bytes();
        let at = bytes.windows(4).position(|w| w == first).unwrap();
        bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        let message = error_of(&bytes);
        assert!(
            message.contains("dense_108") && message.contains("non-finite"),
            "{message}"
        );
    }

    /// The real file with its first float32 datatype message turned into a 32-bit integer.
    #[test]
    fn integer_weights_are_errors() {
        let mut bytes = std::fs::read(zoo_file()).unwrap();
        // Datatype message v1, class 1 (float), little-endian IEEE binary32.
        let float32 = [0x11, 0x20, 0x1f, 0x00, 0x04, 0x00, 0x00, 0x00];
        let at = bytes.windows(8).position(|w| w == float32).unwrap();
        bytes[at] = 0x10; // class 0: fixed point
        let message = error_of(&bytes);
        assert!(message.contains("not floating point"), "{message}");
    }

    #[test]
    fn a_dense_layer_needs_one_kernel_and_one_bias() {
        let names = |list: &[&str]| list.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let dense = names(&["d/kernel:0", "d/bias:0"]);
        assert_eq!(
            kernel_and_bias("d", &dense).unwrap(),
            ("d/kernel:0", "d/bias:0")
        );
        let err = |list: &[&str]| {
            kernel_and_bias("d", &names(list))
                .unwrap_err()
                .report()
                .to_string()
        };
        assert!(err(&["d/kernel:0"]).contains("layer d: no bias"));
        assert!(err(&["d/bias:0"]).contains("layer d: no kernel"));
        assert!(err(&["d/kernel:0", "d/kernel:1", "d/bias:0"]).contains("more than one"));
        assert!(err(&["bn/gamma:0", "bn/beta:0"]).contains("only Dense layers"));
    }

    fn tensor(shape: &[usize]) -> Tensor {
        Tensor {
            shape: shape.to_vec(),
            values: vec![0.5; shape.iter().product()],
        }
    }

    fn raw(name: &str, kernel: &[usize], bias: &[usize]) -> RawLayer {
        RawLayer {
            name: name.into(),
            kernel: tensor(kernel),
            bias: tensor(bias),
        }
    }

    #[test]
    fn shapes_are_checked() {
        let ok = assemble(vec![raw("a", &[3, 2], &[2]), raw("b", &[2, 1], &[1])]).unwrap();
        assert_eq!((ok[1].inputs, ok[1].outputs, ok[1].kernel.len()), (2, 1, 2));
        let err = |layers: Vec<RawLayer>| assemble(layers).unwrap_err().report().to_string();
        assert!(err(vec![]).contains("no dense layers"));
        let chain = err(vec![raw("a", &[3, 2], &[2]), raw("b", &[3, 1], &[1])]);
        assert!(
            chain.contains("layer b") && chain.contains("a, has 2 outputs"),
            "{chain}"
        );
        assert!(err(vec![raw("a", &[3, 2], &[3])]).contains("the bias has shape [3]"));
        assert!(err(vec![raw("a", &[3, 2], &[2, 1])]).contains("the bias has shape"));
        assert!(err(vec![raw("a", &[6], &[6])]).contains("not (inputs, outputs)"));
        assert!(err(vec![raw("a", &[0, 2], &[2])]).contains("empty"));
        let mut nan = raw("a", &[3, 2], &[2]);
        nan.bias.values[1] = f32::INFINITY;
        assert!(err(vec![nan]).contains("layer a: bias: non-finite value inf at flat index 1"));
    }

    #[test]
    fn only_f32_and_f64_are_taken() {
        use hdf5_reader::ByteOrder::LittleEndian;
        let float = |size| Datatype::FloatingPoint {
            size,
            byte_order: LittleEndian,
        };
        assert_eq!(float_size(&float(4)).unwrap(), 4);
        assert_eq!(float_size(&float(8)).unwrap(), 8);
        assert!(
            float_size(&float(2))
                .unwrap_err()
                .to_string()
                .contains("16-bit")
        );
        let int = Datatype::FixedPoint {
            size: 4,
            signed: true,
            byte_order: LittleEndian,
        };
        assert!(
            float_size(&int)
                .unwrap_err()
                .to_string()
                .contains("not floating point")
        );
    }
}
