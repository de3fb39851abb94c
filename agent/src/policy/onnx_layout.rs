//! The ML-Agents 2.0 export layout (docs/design.md#6-policy-file-format) that an ONNX policy must have:
//! the tensor names, the check of a model's declared inputs and outputs and
//! of the shapes a probe run produces, and [`ModelError`].

use std::fmt;
use std::path::{Path, PathBuf};

use lcx_proto::sensor::{CHANNELS, GRID};
use ort::value::{TensorElementType, ValueType};

use super::{CONT_ACTIONS, OBSERVE_BRANCH};
use crate::runtime::RuntimeError;

/// Name of the observation input.
pub const INPUT_OBS: &str = "obs_0";
/// Name of the optional discrete action mask input.
pub const INPUT_MASK: &str = "action_masks";
pub const OUT_CONT: &str = "continuous_actions";
pub const OUT_CONT_DET: &str = "deterministic_continuous_actions";
pub const OUT_DISC: &str = "discrete_actions";
pub const OUT_DISC_DET: &str = "deterministic_discrete_actions";

/// A shape as the model declares it: fixed sizes, or named / unnamed dynamic axes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeclaredShape(pub Vec<Dim>);

/// One axis of a declared shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Dim {
    Fixed(i64),
    Dynamic(String),
}

impl fmt::Display for DeclaredShape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[")?;
        for (i, d) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, ", ")?;
            }
            match d {
                Dim::Fixed(n) => write!(f, "{n}")?,
                Dim::Dynamic(s) if s.is_empty() => write!(f, "?")?,
                Dim::Dynamic(s) => write!(f, "{s}")?,
            }
        }
        write!(f, "]")
    }
}

/// Errors loading a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("model file {} does not exist", path.display())]
    MissingFile { path: PathBuf },
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("cannot read the model file {}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("ONNX Runtime could not load the model {}", path.display())]
    Load {
        path: PathBuf,
        #[source]
        source: ort::Error,
    },
    #[error("model {}: the probe run on an empty grid failed", path.display())]
    Probe {
        path: PathBuf,
        #[source]
        source: ort::Error,
    },
    #[error("model {}: {kind} `{tensor}` is missing (expected {expected}); a policy must use the ML-Agents 2.0 layout (docs/design.md#6-policy-file-format)", path.display())]
    MissingTensor {
        path: PathBuf,
        kind: &'static str,
        tensor: &'static str,
        expected: String,
    },
    #[error("model {}: {kind} `{tensor}` has shape {found}, but the agent needs {expected} (the 4 x 30 x 30 grid encoder, 3 continuous actions, one discrete branch of 2)", path.display())]
    Shape {
        path: PathBuf,
        kind: &'static str,
        tensor: String,
        expected: String,
        found: DeclaredShape,
    },
    #[error("model {}: {kind} `{tensor}` has element type {found}, but the agent needs {expected}", path.display())]
    ElementType {
        path: PathBuf,
        kind: &'static str,
        tensor: String,
        expected: String,
        found: String,
    },
    #[error("model {}: it needs input `{tensor}`, which the agent does not provide (only `obs_0` and `action_masks`)", path.display())]
    UnknownInput { path: PathBuf, tensor: String },
}

/// The element type and shape a tensor declares (`None` for a non-tensor).
fn declared(vt: &ValueType) -> Option<(TensorElementType, DeclaredShape)> {
    match vt {
        ValueType::Tensor {
            ty,
            shape,
            dimension_symbols,
        } => {
            let dims = shape
                .iter()
                .enumerate()
                .map(|(i, &d)| {
                    if d >= 0 {
                        Dim::Fixed(d)
                    } else {
                        Dim::Dynamic(dimension_symbols.get(i).cloned().unwrap_or_default())
                    }
                })
                .collect();
            Some((*ty, DeclaredShape(dims)))
        }
        _ => None,
    }
}

/// True when `shape` matches `want`, where `None` in `want` is the batch axis
/// (dynamic, or fixed to 1: the agent runs one observation at a time). A
/// dynamic axis where a size is wanted passes here (exporters sometimes leave
/// output sizes symbolic); the probe run at load time checks the real sizes.
fn shape_matches(shape: &DeclaredShape, want: &[Option<i64>]) -> bool {
    shape.0.len() == want.len()
        && shape.0.iter().zip(want).all(|(d, w)| match (d, w) {
            (Dim::Dynamic(_), _) | (Dim::Fixed(1), None) => true,
            (Dim::Fixed(n), Some(m)) => n == m,
            _ => false,
        })
}

fn want_str(want: &[Option<i64>]) -> String {
    let parts: Vec<String> = want
        .iter()
        .map(|w| w.map_or("batch".to_string(), |n| n.to_string()))
        .collect();
    format!("[{}]", parts.join(", "))
}

const OBS_WANT: [Option<i64>; 4] = [
    None,
    Some(CHANNELS as i64),
    Some(GRID as i64),
    Some(GRID as i64),
];
const MASK_WANT: [Option<i64>; 2] = [None, Some(OBSERVE_BRANCH as i64)];
const CONT_WANT: [Option<i64>; 2] = [None, Some(CONT_ACTIONS as i64)];
const DISC_WANT: [Option<i64>; 2] = [None, Some(1)];
const FLOAT: &[TensorElementType] = &[TensorElementType::Float32];
/// ML-Agents exports int64; int32 and float32 are accepted too.
const DISCRETE: &[TensorElementType] = &[
    TensorElementType::Int64,
    TensorElementType::Int32,
    TensorElementType::Float32,
];

/// Checks one declared tensor against the wanted shape and element types.
fn check_tensor(
    path: &Path,
    kind: &'static str,
    name: &str,
    vt: &ValueType,
    want: &[Option<i64>],
    types: &[TensorElementType],
) -> Result<(), ModelError> {
    let expected = want_str(want);
    let Some((ty, shape)) = declared(vt) else {
        return Err(ModelError::ElementType {
            path: path.to_path_buf(),
            kind,
            tensor: name.into(),
            expected: format!("a tensor {expected}"),
            found: vt.to_string(),
        });
    };
    if !types.contains(&ty) {
        let expected = types
            .iter()
            .map(|t| t.to_string())
            .collect::<Vec<_>>()
            .join(" or ");
        return Err(ModelError::ElementType {
            path: path.to_path_buf(),
            kind,
            tensor: name.into(),
            expected,
            found: ty.to_string(),
        });
    }
    if !shape_matches(&shape, want) {
        return Err(ModelError::Shape {
            path: path.to_path_buf(),
            kind,
            tensor: name.into(),
            expected,
            found: shape,
        });
    }
    Ok(())
}

/// Checks the declared inputs (`obs_0` required, `action_masks` optional,
/// nothing else); returns whether `action_masks` is declared.
pub fn check_inputs<'a>(
    path: &Path,
    inputs: impl IntoIterator<Item = (&'a str, &'a ValueType)>,
) -> Result<bool, ModelError> {
    let mut has_obs = false;
    let mut has_mask = false;
    for (name, vt) in inputs {
        match name {
            INPUT_OBS => {
                check_tensor(path, "input", INPUT_OBS, vt, &OBS_WANT, FLOAT)?;
                has_obs = true;
            }
            INPUT_MASK => {
                check_tensor(path, "input", INPUT_MASK, vt, &MASK_WANT, FLOAT)?;
                has_mask = true;
            }
            other => {
                return Err(ModelError::UnknownInput {
                    path: path.to_path_buf(),
                    tensor: other.to_string(),
                });
            }
        }
    }
    if !has_obs {
        return Err(ModelError::MissingTensor {
            path: path.to_path_buf(),
            kind: "input",
            tensor: INPUT_OBS,
            expected: format!("float32 {}", want_str(&OBS_WANT)),
        });
    }
    Ok(has_mask)
}

/// Checks that the four action outputs are declared with the right types
/// and shapes (other outputs are ignored).
pub fn check_outputs<'a>(
    path: &Path,
    outputs: impl IntoIterator<Item = (&'a str, &'a ValueType)> + Clone,
) -> Result<(), ModelError> {
    for (name, want, types) in [
        (OUT_CONT_DET, &CONT_WANT, FLOAT),
        (OUT_CONT, &CONT_WANT, FLOAT),
        (OUT_DISC_DET, &DISC_WANT, DISCRETE),
        (OUT_DISC, &DISC_WANT, DISCRETE),
    ] {
        let Some((_, vt)) = outputs.clone().into_iter().find(|(n, _)| *n == name) else {
            let ty = if types.len() == 1 { "float32" } else { "int64" };
            return Err(ModelError::MissingTensor {
                path: path.to_path_buf(),
                kind: "output",
                tensor: name,
                expected: format!("{ty} {}", want_str(want)),
            });
        };
        check_tensor(path, "output", name, vt, want, types)?;
    }
    Ok(())
}

/// Checks the shapes a probe run on one observation produced; `shape_of`
/// gives an output's shape, `None` when the run did not produce it.
pub fn check_produced(
    path: &Path,
    shape_of: impl Fn(&str) -> Option<Vec<i64>>,
) -> Result<(), ModelError> {
    for (name, want) in [
        (OUT_CONT_DET, CONT_ACTIONS as i64),
        (OUT_CONT, CONT_ACTIONS as i64),
        (OUT_DISC_DET, 1),
        (OUT_DISC, 1),
    ] {
        let Some(shape) = shape_of(name) else {
            return Err(ModelError::MissingTensor {
                path: path.to_path_buf(),
                kind: "output",
                tensor: name,
                expected: format!("[batch, {want}]"),
            });
        };
        if shape != [1, want] {
            return Err(ModelError::Shape {
                path: path.to_path_buf(),
                kind: "output",
                tensor: name.to_string(),
                expected: format!("[batch, {want}] (here [1, {want}] for one observation)"),
                found: DeclaredShape(shape.into_iter().map(Dim::Fixed).collect()),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_display_and_match() {
        let s = DeclaredShape(vec![
            Dim::Dynamic("batch".into()),
            Dim::Fixed(4),
            Dim::Fixed(20),
            Dim::Fixed(20),
        ]);
        assert_eq!(s.to_string(), "[batch, 4, 20, 20]");
        assert!(!shape_matches(&s, &[None, Some(4), Some(30), Some(30)]));
        assert!(shape_matches(&s, &[None, Some(4), Some(20), Some(20)]));
        let fixed1 = DeclaredShape(vec![Dim::Fixed(1), Dim::Fixed(2)]);
        assert!(shape_matches(&fixed1, &[None, Some(2)]));
        let fixed8 = DeclaredShape(vec![Dim::Fixed(8), Dim::Fixed(2)]);
        assert!(!shape_matches(&fixed8, &[None, Some(2)]));
        // symbolic sizes pass the declared check (the probe run checks them)
        let symbolic = DeclaredShape(vec![
            Dim::Dynamic("batch".into()),
            Dim::Dynamic("unk__7".into()),
        ]);
        assert!(shape_matches(&symbolic, &[None, Some(3)]));
        assert!(!shape_matches(&symbolic, &[None, Some(3), Some(1)]));
    }
}
