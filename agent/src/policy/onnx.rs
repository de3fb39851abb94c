//! The ONNX policy: a model in the ML-Agents 2.0 export layout (docs/design.md#6-policy-file-format),
//! run with ONNX Runtime through `ort`.
//!
//! At load time the declared inputs and outputs are checked and a probe run
//! checks the shapes the model really produces ([`super::onnx_layout`]; a
//! [`ModelError`] names the tensor and both shapes). Then a copy cut down to the two outputs the agent
//! reads ([`super::onnx_prune`]) replaces the whole model if it gives the same
//! actions on a few test grids. A deterministic model is a pure function of
//! (grid, mask), so a decision whose grid and mask equal the previous one's
//! gets the previous action without a model run.

use std::error::Error;
use std::path::{Path, PathBuf};

use lcx_proto::sensor::{CHANNELS, GRID, OBS_LEN};
use ort::environment::Environment;
use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session};
use ort::value::TensorRef;

use super::onnx_layout::{
    self, INPUT_MASK, INPUT_OBS, ModelError, OUT_CONT, OUT_CONT_DET, OUT_DISC, OUT_DISC_DET,
};
use super::onnx_prune;
use super::{Action, ActionMask, CONT_ACTIONS, OBSERVE_BRANCH, Policy, PolicyError, Sensed};
use crate::runtime;

/// How the ONNX policy chooses its action.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Sampling {
    /// `deterministic_*` outputs (the mean, the arg-max): the default.
    #[default]
    Deterministic,
    /// The sampled `continuous_actions` / `discrete_actions`.
    Stochastic,
}

/// Options of [`OnnxPolicy::load`].
#[derive(Clone, Debug)]
pub struct OnnxOptions {
    pub sampling: Sampling,
    /// ONNX Runtime intra-op threads (1 suits one process per robot).
    pub intra_threads: usize,
    /// Run a copy of the model cut down to the two outputs `sampling` reads
    /// (see [`super::onnx_prune`]); false runs every node of the file.
    pub prune_graph: bool,
}

impl Default for OnnxOptions {
    fn default() -> Self {
        Self {
            sampling: Sampling::Deterministic,
            intra_threads: 1,
            prune_graph: true,
        }
    }
}

/// Grids to compare two copies of a model on: empty, and three with a few
/// cells set in every channel (a fixed pattern, no randomness).
fn test_grids() -> Vec<Box<[f32; OBS_LEN]>> {
    (0..4u32)
        .map(|k| {
            let mut grid = Box::new([0.0f32; OBS_LEN]);
            if k > 0 {
                for (i, cell) in grid.iter_mut().enumerate() {
                    let h = (i as u32).wrapping_mul(2_654_435_761).wrapping_add(k * 97) >> 24;
                    if h < 8 * k {
                        *cell = 1.0;
                    }
                }
            }
            grid
        })
        .collect()
}

/// What a deterministic model answered last.
struct LastDecision {
    grid: Box<[f32; OBS_LEN]>,
    mask: ActionMask,
    action: Action,
}

/// A policy in the ML-Agents 2.0 ONNX layout.
pub struct OnnxPolicy {
    session: Session,
    /// Asks only for the two outputs `sampling` reads (ONNX Runtime still runs
    /// every node of the graph it holds: the pruned copy is what saves time).
    run_options: RunOptions<HasSelectedOutputs>,
    /// Whether `session` holds the pruned copy of the model.
    pruned: bool,
    /// The previous deterministic decision, reused when the same grid and
    /// mask come again (only the previous one: a 64-entry cache found under
    /// 1% more repeats than this in a 15,000-tick run).
    last_decision: Option<LastDecision>,
    /// Decisions answered from `last_decision` instead of a model run.
    repeated_grids: u64,
    path: PathBuf,
    has_mask: bool,
    sampling: Sampling,
    name: String,
}

impl OnnxPolicy {
    /// Loads and checks a model. Needs ONNX Runtime (see [`crate::runtime`]).
    pub fn load(path: impl AsRef<Path>, options: &OnnxOptions) -> Result<Self, ModelError> {
        let path = path.as_ref().to_path_buf();
        if !path.is_file() {
            return Err(ModelError::MissingFile { path });
        }
        let bytes = std::fs::read(&path).map_err(|source| ModelError::Read {
            path: path.clone(),
            source,
        })?;
        let load_err = |source: ort::Error| ModelError::Load {
            path: path.clone(),
            source,
        };
        let env = runtime::environment()?;
        let session = Self::session(&env, &bytes, options).map_err(load_err)?;
        let has_mask = onnx_layout::check_inputs(
            &path,
            session.inputs().iter().map(|i| (i.name(), i.dtype())),
        )?;
        onnx_layout::check_outputs(
            &path,
            session.outputs().iter().map(|o| (o.name(), o.dtype())),
        )?;
        let name = format!(
            "onnx:{}",
            path.file_name().and_then(|n| n.to_str()).unwrap_or("model")
        );
        let (cont_name, disc_name) = Self::output_names(options.sampling);
        let run_options = RunOptions::new()
            .map_err(load_err)?
            .with_outputs(OutputSelector::no_default().with(cont_name).with(disc_name));
        let mut policy = Self {
            session,
            run_options,
            pruned: false,
            last_decision: None,
            repeated_grids: 0,
            path,
            has_mask,
            sampling: options.sampling,
            name,
        };
        policy.probe()?;
        if options.prune_graph {
            policy.use_pruned_copy(&env, &bytes, options);
        }
        tracing::info!(model = %policy.path.display(), has_mask, sampling = ?options.sampling, pruned = policy.pruned, "loaded policy");
        Ok(policy)
    }

    /// A session on model bytes, with the agent's thread settings.
    fn session(env: &Environment, bytes: &[u8], options: &OnnxOptions) -> ort::Result<Session> {
        Session::builder(env)?
            .with_intra_threads(options.intra_threads.max(1))?
            .with_inter_threads(1)?
            .commit_from_memory(bytes)
    }

    /// Swaps in the model cut down to the outputs it reads, if that copy
    /// builds and gives the same actions as the whole model on a few test
    /// grids; otherwise keeps the whole model and says why.
    fn use_pruned_copy(&mut self, env: &Environment, bytes: &[u8], options: &OnnxOptions) {
        let (cont_name, disc_name) = Self::output_names(self.sampling);
        let pruned = match onnx_prune::keep_outputs(bytes, &[cont_name, disc_name]) {
            Ok(pruned) => pruned,
            Err(e) => {
                tracing::warn!(model = %self.path.display(), error = &e as &dyn Error, "running the whole model: cannot prune it");
                return;
            }
        };
        let session = match Self::session(env, &pruned, options) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(model = %self.path.display(), error = &e as &dyn Error, "running the whole model: the pruned copy does not load");
                return;
            }
        };
        // Sampled outputs differ from call to call, so only the
        // deterministic ones can be compared; sampled ones must still run.
        let grids = test_grids();
        let mut cases: Vec<(&[f32; OBS_LEN], ActionMask)> = grids
            .iter()
            .flat_map(|g| {
                [
                    ActionMask::default(),
                    ActionMask {
                        observe_allowed: false,
                    },
                ]
                .map(|m| (&**g, m))
            })
            .collect();
        let sampled = self.sampling == Sampling::Stochastic;
        if sampled {
            cases.truncate(1);
        }
        let whole: Vec<_> = cases.iter().map(|&(g, m)| self.infer(g, m)).collect();
        let full_session = std::mem::replace(&mut self.session, session);
        let same = cases
            .iter()
            .zip(&whole)
            .all(|(&(g, m), w)| match (w, self.infer(g, m)) {
                (Ok(_), Ok(_)) if sampled => true,
                (Ok(a), Ok(b)) => {
                    a.observe == b.observe
                        && [
                            a.forward - b.forward,
                            a.right - b.right,
                            a.rotate - b.rotate,
                        ]
                        .iter()
                        .all(|d| d.abs() <= 1e-5)
                }
                _ => false,
            });
        if !same {
            tracing::warn!(model = %self.path.display(), "running the whole model: the pruned copy gives other actions");
            self.session = full_session;
            return;
        }
        self.pruned = true;
    }

    /// Whether the pruned copy of the model is the one running.
    pub fn is_pruned(&self) -> bool {
        self.pruned
    }

    /// Runs the model once on an empty grid and checks the shapes it really
    /// produces (declared shapes may leave sizes symbolic).
    fn probe(&mut self) -> Result<(), ModelError> {
        let path = self.path.clone();
        let load_err = |source: ort::Error| ModelError::Probe {
            path: path.clone(),
            source,
        };
        let obs = vec![0.0f32; OBS_LEN];
        let mask = ActionMask::default().as_input();
        let obs_t = TensorRef::from_array_view(([1usize, CHANNELS, GRID, GRID], &obs[..]))
            .map_err(load_err)?;
        let outputs = if self.has_mask {
            let mask_t = TensorRef::from_array_view(([1usize, OBSERVE_BRANCH], &mask[..]))
                .map_err(load_err)?;
            self.session
                .run(ort::inputs![INPUT_OBS => obs_t, INPUT_MASK => mask_t])
        } else {
            self.session.run(ort::inputs![INPUT_OBS => obs_t])
        }
        .map_err(load_err)?;
        onnx_layout::check_produced(&path, |name| {
            outputs.get(name).map(|v| {
                v.dtype()
                    .tensor_shape()
                    .map(|s| s.to_vec())
                    .unwrap_or_default()
            })
        })
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the model declares `action_masks`.
    pub fn has_mask(&self) -> bool {
        self.has_mask
    }

    /// The (continuous, discrete) outputs read with `sampling`.
    fn output_names(sampling: Sampling) -> (&'static str, &'static str) {
        match sampling {
            Sampling::Deterministic => (OUT_CONT_DET, OUT_DISC_DET),
            Sampling::Stochastic => (OUT_CONT, OUT_DISC),
        }
    }

    /// Runs the model on one observation.
    pub fn infer(&mut self, obs: &[f32; OBS_LEN], mask: ActionMask) -> Result<Action, PolicyError> {
        let inf = PolicyError::Inference;
        let obs_t =
            TensorRef::from_array_view(([1usize, CHANNELS, GRID, GRID], &obs[..])).map_err(inf)?;
        let mask_in = mask.as_input();
        let (cont_name, disc_name) = Self::output_names(self.sampling);
        let outputs = if self.has_mask {
            let mask_t = TensorRef::from_array_view(([1usize, OBSERVE_BRANCH], &mask_in[..]))
                .map_err(inf)?;
            self.session
                .run_with_options(
                    ort::inputs![INPUT_OBS => obs_t, INPUT_MASK => mask_t],
                    &self.run_options,
                )
                .map_err(inf)?
        } else {
            self.session
                .run_with_options(ort::inputs![INPUT_OBS => obs_t], &self.run_options)
                .map_err(inf)?
        };
        let cont = outputs.get(cont_name).ok_or(PolicyError::BadOutput {
            tensor: cont_name,
            problem: "missing".into(),
        })?;
        let (_, c) =
            cont.try_extract_tensor::<f32>()
                .map_err(|source| PolicyError::ReadOutput {
                    tensor: cont_name,
                    source,
                })?;
        if c.len() < CONT_ACTIONS {
            return Err(PolicyError::BadOutput {
                tensor: cont_name,
                problem: format!("{} values, expected {CONT_ACTIONS}", c.len()),
            });
        }
        let disc = outputs.get(disc_name).ok_or(PolicyError::BadOutput {
            tensor: disc_name,
            problem: "missing".into(),
        })?;
        let choice: i64 = if let Ok((_, d)) = disc.try_extract_tensor::<i64>() {
            d.first().copied()
        } else if let Ok((_, d)) = disc.try_extract_tensor::<i32>() {
            d.first().map(|v| i64::from(*v))
        } else if let Ok((_, d)) = disc.try_extract_tensor::<f32>() {
            d.first().map(|v| v.round() as i64)
        } else {
            None
        }
        .ok_or(PolicyError::BadOutput {
            tensor: disc_name,
            problem: "no int64, int32 or float32 value".into(),
        })?;
        Ok(Action {
            forward: c[0],
            right: c[1],
            rotate: c[2],
            observe: choice == 1 && mask.observe_allowed,
            ..Action::default()
        })
    }
}

impl Policy for OnnxPolicy {
    fn name(&self) -> &str {
        &self.name
    }
    fn decide(&mut self, sensed: &Sensed<'_>, mask: ActionMask) -> Result<Action, PolicyError> {
        // The model is a pure function of (grid, mask): a grid equal to the
        // previous one (a robot pressed against a wall, or turning where
        // nothing is in range) gets the previous answer without a run.
        let deterministic = self.sampling == Sampling::Deterministic;
        if deterministic
            && let Some(last) = &self.last_decision
            && last.mask == mask
            && last.grid[..] == sensed.obs[..]
        {
            self.repeated_grids += 1;
            return Ok(last.action);
        }
        let a = self.infer(sensed.obs, mask)?;
        if deterministic {
            match &mut self.last_decision {
                Some(last) => {
                    last.grid.copy_from_slice(&sensed.obs[..]);
                    last.mask = mask;
                    last.action = a;
                }
                None => {
                    self.last_decision = Some(LastDecision {
                        grid: Box::new(*sensed.obs),
                        mask,
                        action: a,
                    })
                }
            }
        }
        Ok(a)
    }
    fn stats(&self) -> serde_json::Value {
        serde_json::json!({ "repeated_grids": self.repeated_grids, "pruned_graph": self.pruned })
    }
}
