//! Policies: what the robot does at each decision.
//!
//! A [`Policy`] maps the encoded sensor grid (CHW `[4, 30, 30]`, the shared
//! encoder of `lcx_proto::sensor`) and an [`ActionMask`] to an [`Action`]:
//! a body-frame velocity command `(forward, right, rotate)` in `[-1, 1]` and
//! whether to observe (and so communicate) now.
//!
//! - [`OnnxPolicy`]: a model in the ML-Agents 2.0 export layout (DESIGN 6),
//!   run with ONNX Runtime through `ort`. Its declared tensors are checked at
//!   load time; a mismatching model is refused with [`ModelError`].
//! - [`GreedyPolicy`]: the sanity baseline of DESIGN 9.
//! - [`crate::lcca::LccaPolicy`]: the LCCA frontier baseline of DESIGN 9,
//!   planning from the server's `POST /v1/lcca/plan`.

use std::fmt;
use std::path::{Path, PathBuf};

use lcx_proto::sensor::{CH_OBSTACLE, CH_UNDETECTED, CHANNELS, GRID, OBS_LEN, Scan};
pub use lcx_proto::sim_api::WakeOn;
use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session};
use ort::value::{TensorElementType, TensorRef, ValueType};

use crate::runtime::{self, RuntimeError};

/// Name of the observation input.
pub const INPUT_OBS: &str = "obs_0";
/// Name of the optional discrete action mask input.
pub const INPUT_MASK: &str = "action_masks";
pub const OUT_CONT: &str = "continuous_actions";
pub const OUT_CONT_DET: &str = "deterministic_continuous_actions";
pub const OUT_DISC: &str = "discrete_actions";
pub const OUT_DISC_DET: &str = "deterministic_discrete_actions";
/// Continuous action size: forward, right, rotate.
pub const CONT_ACTIONS: usize = 3;
/// Discrete branch size: 0 = keep going, 1 = observe and communicate.
pub const OBSERVE_BRANCH: usize = 2;

/// One decision.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Action {
    /// Forward speed command, `[-1, 1]` (x 2 m/s).
    pub forward: f32,
    /// Rightward speed command, `[-1, 1]` (x 2 m/s).
    pub right: f32,
    /// Turn rate command, `[-1, 1]` (x 5 pi / 3 rad/s), > 0 counter-clockwise.
    pub rotate: f32,
    /// Observe now: the landmarks in sight form an observation sent to the server.
    pub observe: bool,
    /// Decision ticks to keep this command before deciding again (0 and 1
    /// both mean: decide at the next tick). A hint: the agent may decide
    /// sooner (`--no-hold`, a `wake` condition), and tells the policy how many
    /// ticks really passed in [`Sensed::elapsed`].
    pub hold: u32,
    /// What should end the hold early (the sim watches for it).
    pub wake: WakeOn,
}

impl Action {
    /// `[forward, right, rotate]`, each clamped to `[-1, 1]` (NaN becomes 0).
    pub fn command(&self) -> [f32; 3] {
        let c = |v: f32| if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) };
        [c(self.forward), c(self.right), c(self.rotate)]
    }
}

/// Which choices of the observe branch are allowed (ML-Agents `action_masks`,
/// one branch of size 2: index 0 = don't observe, 1 = observe).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ActionMask {
    pub observe_allowed: bool,
}

impl Default for ActionMask {
    fn default() -> Self {
        Self {
            observe_allowed: true,
        }
    }
}

impl ActionMask {
    /// As the model input: 1.0 = allowed.
    pub fn as_input(&self) -> [f32; OBSERVE_BRANCH] {
        [1.0, if self.observe_allowed { 1.0 } else { 0.0 }]
    }
}

/// What a policy gets at a decision.
pub struct Sensed<'a> {
    /// The encoded grid, CHW `[4, 30, 30]`.
    pub obs: &'a [f32; OBS_LEN],
    /// The raw scan (body frame), for baselines that need more than the grid.
    pub scan: &'a Scan,
    /// Landmarks in line of sight that are not in the agent's complex yet
    /// (neither in the replica nor in its own pending observations).
    pub undetected_in_sight: usize,
    /// Decision ticks since the previous decision (0 at the first one; 1
    /// without holds, unless a realtime agent fell behind).
    pub elapsed: u32,
}

/// Errors while deciding.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("inference failed: {0}")]
    Inference(String),
    #[error("model output {tensor}: {problem}")]
    BadOutput {
        tensor: &'static str,
        problem: String,
    },
}

/// A policy: one decision per call.
pub trait Policy: Send {
    /// Short name for logs and metrics.
    fn name(&self) -> &str;
    /// Decide. With `mask.observe_allowed == false` the answer must not observe.
    fn decide(&mut self, sensed: &Sensed<'_>, mask: ActionMask) -> Result<Action, PolicyError>;
    /// Called once after registration with the sim: the agent id used with
    /// the server and the decision period in seconds.
    fn on_registered(&mut self, _agent: u64, _decision_period_s: f32) {}
    /// Policy-specific counters for the exit summary (`policy_stats`).
    fn stats(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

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
    #[error("ONNX Runtime could not load the model {}: {reason}", path.display())]
    Load { path: PathBuf, reason: String },
    #[error("model {}: {kind} `{tensor}` is missing (expected {expected}); a policy must use the ML-Agents 2.0 layout (DESIGN section 6)", path.display())]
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
    /// (see [`crate::onnx_prune`]); false runs every node of the file.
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

impl OnnxPolicy {
    /// Loads and checks a model. Needs ONNX Runtime (see [`crate::runtime`]).
    pub fn load(path: impl AsRef<Path>, options: &OnnxOptions) -> Result<Self, ModelError> {
        let path = path.as_ref().to_path_buf();
        if !path.is_file() {
            return Err(ModelError::MissingFile { path });
        }
        let load_err = |reason: String| ModelError::Load {
            path: path.clone(),
            reason,
        };
        let bytes = std::fs::read(&path).map_err(|e| load_err(format!("cannot read it: {e}")))?;
        let session = Self::session(&bytes, options).map_err(load_err)?;
        let has_mask = Self::check(&session, &path)?;
        let name = format!(
            "onnx:{}",
            path.file_name().and_then(|n| n.to_str()).unwrap_or("model")
        );
        let (cont_name, disc_name) = Self::output_names(options.sampling);
        let run_options = RunOptions::new()
            .map_err(|e| load_err(e.to_string()))?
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
            policy.use_pruned_copy(&bytes, options);
        }
        tracing::info!(model = %policy.path.display(), has_mask, sampling = ?options.sampling, pruned = policy.pruned, "loaded policy");
        Ok(policy)
    }

    /// A session on model bytes, with the agent's thread settings.
    fn session(bytes: &[u8], options: &OnnxOptions) -> Result<Session, String> {
        let env = runtime::environment().map_err(|e| e.to_string())?;
        Session::builder(&env)
            .map_err(|e| e.to_string())?
            .with_intra_threads(options.intra_threads.max(1))
            .map_err(|e| e.to_string())?
            .with_inter_threads(1)
            .map_err(|e| e.to_string())?
            .commit_from_memory(bytes)
            .map_err(|e| e.to_string())
    }

    /// Swaps in the model cut down to the outputs it reads, if that copy
    /// builds and gives the same actions as the whole model on a few test
    /// grids; otherwise keeps the whole model and says why.
    fn use_pruned_copy(&mut self, bytes: &[u8], options: &OnnxOptions) {
        let (cont_name, disc_name) = Self::output_names(self.sampling);
        let pruned = match crate::onnx_prune::keep_outputs(bytes, &[cont_name, disc_name]) {
            Ok(pruned) => pruned,
            Err(e) => {
                tracing::warn!(model = %self.path.display(), "running the whole model: cannot prune it ({e})");
                return;
            }
        };
        let session = match Self::session(&pruned, options) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(model = %self.path.display(), "running the whole model: the pruned copy does not load ({e})");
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
        let load_err = |reason: String| ModelError::Load {
            path: path.clone(),
            reason: format!("probe run failed: {reason}"),
        };
        let obs = vec![0.0f32; OBS_LEN];
        let mask = ActionMask::default().as_input();
        let obs_t = TensorRef::from_array_view(([1usize, CHANNELS, GRID, GRID], &obs[..]))
            .map_err(|e| load_err(e.to_string()))?;
        let outputs = if self.has_mask {
            let mask_t = TensorRef::from_array_view(([1usize, OBSERVE_BRANCH], &mask[..]))
                .map_err(|e| load_err(e.to_string()))?;
            self.session
                .run(ort::inputs![INPUT_OBS => obs_t, INPUT_MASK => mask_t])
        } else {
            self.session.run(ort::inputs![INPUT_OBS => obs_t])
        }
        .map_err(|e| load_err(e.to_string()))?;
        for (name, want) in [
            (OUT_CONT_DET, CONT_ACTIONS as i64),
            (OUT_CONT, CONT_ACTIONS as i64),
            (OUT_DISC_DET, 1),
            (OUT_DISC, 1),
        ] {
            let Some(v) = outputs.get(name) else {
                return Err(ModelError::MissingTensor {
                    path: path.clone(),
                    kind: "output",
                    tensor: name,
                    expected: format!("[batch, {want}]"),
                });
            };
            let shape: Vec<i64> = v
                .dtype()
                .tensor_shape()
                .map(|s| s.to_vec())
                .unwrap_or_default();
            if shape != [1, want] {
                return Err(ModelError::Shape {
                    path: path.clone(),
                    kind: "output",
                    tensor: name.to_string(),
                    expected: format!("[batch, {want}] (here [1, {want}] for one observation)"),
                    found: DeclaredShape(shape.into_iter().map(Dim::Fixed).collect()),
                });
            }
        }
        Ok(())
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the model declares `action_masks`.
    pub fn has_mask(&self) -> bool {
        self.has_mask
    }

    /// Checks the declared inputs and outputs; returns whether `action_masks` is declared.
    fn check(session: &Session, path: &Path) -> Result<bool, ModelError> {
        let obs_want = [
            None,
            Some(CHANNELS as i64),
            Some(GRID as i64),
            Some(GRID as i64),
        ];
        let mask_want = [None, Some(OBSERVE_BRANCH as i64)];
        let cont_want = [None, Some(CONT_ACTIONS as i64)];
        let disc_want = [None, Some(1)];

        let check_one = |kind: &'static str,
                         name: &str,
                         vt: &ValueType,
                         want: &[Option<i64>],
                         types: &[TensorElementType]|
         -> Result<(), ModelError> {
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
        };

        let mut has_obs = false;
        let mut has_mask = false;
        for input in session.inputs() {
            match input.name() {
                INPUT_OBS => {
                    check_one(
                        "input",
                        INPUT_OBS,
                        input.dtype(),
                        &obs_want,
                        &[TensorElementType::Float32],
                    )?;
                    has_obs = true;
                }
                INPUT_MASK => {
                    check_one(
                        "input",
                        INPUT_MASK,
                        input.dtype(),
                        &mask_want,
                        &[TensorElementType::Float32],
                    )?;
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
                expected: format!("float32 {}", want_str(&obs_want)),
            });
        }
        let float = [TensorElementType::Float32];
        let discrete = [
            TensorElementType::Int64,
            TensorElementType::Int32,
            TensorElementType::Float32,
        ];
        for (name, want, types) in [
            (OUT_CONT_DET, &cont_want[..], &float[..]),
            (OUT_CONT, &cont_want[..], &float[..]),
            (OUT_DISC_DET, &disc_want[..], &discrete[..]),
            (OUT_DISC, &disc_want[..], &discrete[..]),
        ] {
            let Some(out) = session.outputs().iter().find(|o| o.name() == name) else {
                let ty = if types.len() == 1 { "float32" } else { "int64" };
                return Err(ModelError::MissingTensor {
                    path: path.to_path_buf(),
                    kind: "output",
                    tensor: name,
                    expected: format!("{ty} {}", want_str(want)),
                });
            };
            check_one("output", name, out.dtype(), want, types)?;
        }
        Ok(has_mask)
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
        let inf = |e: ort::Error| PolicyError::Inference(e.to_string());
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
        let (_, c) = cont
            .try_extract_tensor::<f32>()
            .map_err(|e| PolicyError::BadOutput {
                tensor: cont_name,
                problem: e.to_string(),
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

/// Greedy baseline (DESIGN 9): drive toward the nearest undetected landmark on
/// the grid (channel 0), observe only when an undetected landmark is in line
/// of sight. With none on the grid it wanders: straight ahead, a random turn
/// now and then (1% per decision), turning on the spot while an obstacle
/// blocks the way ahead. Obstacles close by push it away in every case.
///
/// A chase that has not led to an observation within [`GREEDY_CHASE_LIMIT`]
/// decisions (the landmark is on the grid but behind an obstacle, so pushing
/// at it only presses the robot against the obstacle) is given up: the robot
/// wanders for [`GREEDY_GIVE_UP_TICKS`] decisions ignoring the grid's targets.
///
/// A wander leg (straight or turning, nothing within [`GREEDY_WAKE_OBSTACLE_M`])
/// is sent as one hold that a landmark entering sensor range or an obstacle
/// coming close ends early, because until then every decision would repeat
/// the same command; the random turn is drawn up front with the same
/// distribution as a per-decision coin.
pub struct GreedyPolicy {
    rng: rand::rngs::StdRng,
    /// Direction of the current or last turn: +1 counter-clockwise, -1 clockwise.
    turn: f32,
    /// Decisions left in the current wander turn.
    turning: u32,
    /// Decisions of straight wander left before the next random turn (0 = draw anew).
    straight: u32,
    /// Which wander counter the previous command consumed.
    last: WanderLeg,
    /// Decisions spent chasing since the last observation.
    chasing: u32,
    /// Ticks left of wandering after a chase was given up.
    given_up: u32,
    /// Chases given up so far (for the exit summary).
    chases_given_up: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum WanderLeg {
    None,
    Straight,
    Turning,
}

/// Chance per decision that a straight wander turns (about every 10 s).
const GREEDY_TURN_CHANCE: f64 = 0.01;
/// Obstacle cells within this distance (cell centre) push the greedy robot away.
const GREEDY_REPEL_M: f32 = 4.0;
/// A wander hold ends when an obstacle comes this close: the repulsion radius
/// plus half a cell diagonal, so no obstacle cell within [`GREEDY_REPEL_M`] is missed.
pub const GREEDY_WAKE_OBSTACLE_M: f32 = 5.0;
/// Decisions a chase may last without an observation (10 s: 20 m of driving,
/// more than the way to anything on the 15 m grid).
pub const GREEDY_CHASE_LIMIT: u32 = 100;
/// Decisions of wander after a chase was given up.
pub const GREEDY_GIVE_UP_TICKS: u32 = 100;

impl GreedyPolicy {
    pub fn new(seed: u64) -> Self {
        use rand::SeedableRng;
        Self {
            rng: rand::rngs::StdRng::seed_from_u64(seed),
            turn: 1.0,
            turning: 0,
            straight: 0,
            last: WanderLeg::None,
            chasing: 0,
            given_up: 0,
            chases_given_up: 0,
        }
    }

    /// Decisions until the per-decision coin first comes up (>= 1).
    fn draw_straight_run(&mut self) -> u32 {
        use rand::Rng;
        let mut n = 1;
        while n < lcx_proto::sim_api::MAX_HOLD_TICKS && !self.rng.random_bool(GREEDY_TURN_CHANCE) {
            n += 1;
        }
        n
    }
}

/// Body-frame centre `(x forward, y left)` of grid cell `(row, col)`.
#[inline]
pub fn cell_centre(row: usize, col: usize) -> (f32, f32) {
    let half = GRID as f32 / 2.0;
    (half - 0.5 - row as f32, half - 0.5 - col as f32)
}

impl Policy for GreedyPolicy {
    fn name(&self) -> &str {
        "greedy"
    }

    fn stats(&self) -> serde_json::Value {
        serde_json::json!({ "chases_given_up": self.chases_given_up })
    }

    fn decide(&mut self, sensed: &Sensed<'_>, mask: ActionMask) -> Result<Action, PolicyError> {
        use rand::Rng;
        // the ticks since the previous decision drove the previous wander leg
        match self.last {
            WanderLeg::Straight => {
                self.straight = self.straight.saturating_sub(sensed.elapsed);
                if self.straight == 0 {
                    // the coin came up: a random turn of 15 degrees a decision
                    // (0.5 x 300 deg/s for 0.1 s), 2 to 12 decisions long
                    self.turn = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                    self.turning = self.rng.random_range(2..=12);
                }
            }
            WanderLeg::Turning => self.turning = self.turning.saturating_sub(sensed.elapsed),
            WanderLeg::None => {}
        }
        self.last = WanderLeg::None;
        self.given_up = self.given_up.saturating_sub(sensed.elapsed);
        let cells = GRID * GRID;
        let obs = sensed.obs;
        // nearest undetected landmark
        let mut target: Option<(f32, f32, f32)> = None;
        // obstacle repulsion, and whether the way ahead is blocked
        let (mut rx, mut ry) = (0.0f32, 0.0f32);
        let mut near_obstacle = false;
        let mut blocked_ahead = false;
        for row in 0..GRID {
            for col in 0..GRID {
                let i = row * GRID + col;
                let (x, y) = cell_centre(row, col);
                let d2 = x * x + y * y;
                if obs[CH_UNDETECTED * cells + i] > 0.5 && target.is_none_or(|t| d2 < t.2) {
                    target = Some((x, y, d2));
                }
                if obs[CH_OBSTACLE * cells + i] > 0.5 && d2 < GREEDY_REPEL_M * GREEDY_REPEL_M {
                    near_obstacle = true;
                    let d = d2.sqrt().max(0.3);
                    rx -= x / (d * d * d);
                    ry -= y / (d * d * d);
                    if x > 0.0 && x < GREEDY_REPEL_M && y.abs() < 2.0 {
                        blocked_ahead = true;
                    }
                }
            }
        }
        let observe = mask.observe_allowed && sensed.undetected_in_sight > 0;
        if observe || target.is_none() {
            self.chasing = 0;
        } else if self.given_up == 0 {
            self.chasing += 1;
            if self.chasing > GREEDY_CHASE_LIMIT {
                self.chasing = 0;
                self.given_up = GREEDY_GIVE_UP_TICKS;
                self.chases_given_up += 1;
            }
        }
        if self.given_up > 0 {
            target = None;
        }
        let (mut fwd, mut left, rotate);
        let mut hold = 1;
        if let Some((x, y, d2)) = target {
            let d = d2.sqrt().max(1e-3);
            // holonomic: move straight at it, and turn to face it
            fwd = x / d;
            left = y / d;
            rotate = (y.atan2(x) / std::f32::consts::PI * 2.0).clamp(-1.0, 1.0);
        } else {
            fwd = 1.0;
            left = 0.0;
            if blocked_ahead {
                fwd = 0.0;
                rotate = self.turn;
                self.turning = 0;
            } else if self.turning > 0 {
                rotate = 0.5 * self.turn;
                self.last = WanderLeg::Turning;
                hold = self.turning;
            } else {
                if self.straight == 0 {
                    self.straight = self.draw_straight_run();
                }
                rotate = 0.0;
                self.last = WanderLeg::Straight;
                hold = self.straight;
            }
        }
        fwd += 2.0 * rx;
        left += 2.0 * ry;
        let n = (fwd * fwd + left * left).sqrt();
        if n > 1.0 {
            fwd /= n;
            left /= n;
        }
        // a hold only while the command cannot change: nothing to chase, nothing to avoid
        if near_obstacle || observe {
            hold = 1;
        }
        if self.given_up > 0 {
            // decide again when the grid's targets count again
            hold = hold.min(self.given_up);
        }
        let wake = if hold > 1 {
            WakeOn {
                landmark_enters_range: self.given_up == 0,
                obstacle_within_m: Some(GREEDY_WAKE_OBSTACLE_M),
            }
        } else {
            WakeOn::default()
        };
        Ok(Action {
            forward: fwd,
            right: -left,
            rotate,
            observe,
            hold,
            wake,
        })
    }
}

/// Which policy to run, as given on the command line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PolicySpec {
    /// An ONNX model file.
    Onnx(PathBuf),
    /// The greedy baseline.
    Greedy,
    /// The LCCA frontier baseline (DESIGN 9, [`crate::lcca`]): plans from the
    /// server's `POST /v1/lcca/plan`.
    Lcca,
}

impl std::str::FromStr for PolicySpec {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s {
            "greedy" => PolicySpec::Greedy,
            "lcca" => PolicySpec::Lcca,
            path => PolicySpec::Onnx(PathBuf::from(path)),
        })
    }
}

/// Errors building a policy from a [`PolicySpec`].
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("the `lcca` policy needs the server URL")]
    LccaNeedsServer,
}

impl PolicySpec {
    /// Builds the policy. `seed` drives the baselines' randomness; `server`
    /// is the server's base URL (LCCA plans come from it).
    pub fn build(
        &self,
        options: &OnnxOptions,
        seed: u64,
        server: Option<&str>,
    ) -> Result<Box<dyn Policy>, BuildError> {
        Ok(match self {
            PolicySpec::Onnx(path) => Box::new(OnnxPolicy::load(path, options)?),
            PolicySpec::Greedy => Box::new(GreedyPolicy::new(seed)),
            PolicySpec::Lcca => {
                let server = server.ok_or(BuildError::LccaNeedsServer)?;
                Box::new(crate::lcca::LccaPolicy::new(
                    Box::new(crate::lcca::HttpPlanner::new(server)),
                    seed,
                ))
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensed<'a>(obs: &'a [f32; OBS_LEN], scan: &'a Scan, undetected: usize) -> Sensed<'a> {
        Sensed {
            obs,
            scan,
            undetected_in_sight: undetected,
            elapsed: 1,
        }
    }

    #[test]
    fn greedy_heads_for_the_nearest_undetected_landmark() {
        let mut obs = [0.0f32; OBS_LEN];
        // far one ahead-left, near one behind-right
        obs[CH_UNDETECTED * GRID * GRID + 2 * GRID + 5] = 1.0;
        obs[CH_UNDETECTED * GRID * GRID + 20 * GRID + 20] = 1.0; // (x -5.5, y -5.5)
        let scan = Scan::default();
        let mut g = GreedyPolicy::new(1);
        let a = g
            .decide(&sensed(&obs, &scan, 1), ActionMask::default())
            .unwrap();
        assert!(a.forward < 0.0 && a.right > 0.0, "{a:?}");
        assert!(a.observe);
        let a = g
            .decide(&sensed(&obs, &scan, 0), ActionMask::default())
            .unwrap();
        assert!(!a.observe);
        let a = g
            .decide(
                &sensed(&obs, &scan, 3),
                ActionMask {
                    observe_allowed: false,
                },
            )
            .unwrap();
        assert!(!a.observe);
    }

    #[test]
    fn greedy_turns_away_from_a_wall_ahead() {
        let mut obs = [0.0f32; OBS_LEN];
        for row in 11..14 {
            for col in 10..20 {
                obs[CH_OBSTACLE * GRID * GRID + row * GRID + col] = 1.0;
            }
        }
        let scan = Scan::default();
        let a = GreedyPolicy::new(1)
            .decide(&sensed(&obs, &scan, 0), ActionMask::default())
            .unwrap();
        assert!(a.forward <= 0.0, "{a:?}");
        assert!(a.rotate.abs() > 0.5);
    }

    #[test]
    fn action_command_is_clamped() {
        let a = Action {
            forward: 3.0,
            right: -7.0,
            rotate: f32::NAN,
            ..Action::default()
        };
        assert_eq!(a.command(), [1.0, -1.0, 0.0]);
    }

    #[test]
    fn spec_parses() {
        assert_eq!("greedy".parse::<PolicySpec>().unwrap(), PolicySpec::Greedy);
        assert_eq!("lcca".parse::<PolicySpec>().unwrap(), PolicySpec::Lcca);
        assert_eq!(
            "m.onnx".parse::<PolicySpec>().unwrap(),
            PolicySpec::Onnx("m.onnx".into())
        );
    }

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

    /// Drives a greedy policy over a fixed grid for `ticks` ticks, at every
    /// tick or following its holds; returns the per-tick commands and the
    /// number of decisions.
    fn greedy_commands(
        g: &mut GreedyPolicy,
        obs: &[f32; OBS_LEN],
        ticks: usize,
        holds: bool,
    ) -> (Vec<[f32; 3]>, usize) {
        let scan = Scan::default();
        let (mut cmds, mut decisions, mut elapsed) = (Vec::new(), 0, 0);
        while cmds.len() < ticks {
            let a = g
                .decide(
                    &Sensed {
                        obs,
                        scan: &scan,
                        undetected_in_sight: 0,
                        elapsed,
                    },
                    ActionMask::default(),
                )
                .unwrap();
            decisions += 1;
            let n = if holds { a.hold.max(1) as usize } else { 1 };
            if n > 1 {
                assert!(
                    a.wake.obstacle_within_m.is_some(),
                    "a wander hold must wake near obstacles"
                );
            }
            cmds.extend(std::iter::repeat_n(a.command(), n));
            elapsed = n as u32;
        }
        cmds.truncate(ticks);
        (cmds, decisions)
    }

    #[test]
    fn greedy_wander_holds_drive_what_deciding_every_tick_does() {
        let obs = [0.0f32; OBS_LEN];
        let (c1, d1) = greedy_commands(&mut GreedyPolicy::new(5), &obs, 20_000, false);
        let (c2, d2) = greedy_commands(&mut GreedyPolicy::new(5), &obs, 20_000, true);
        assert_eq!(c1, c2);
        assert_eq!(d1, 20_000);
        assert!(d2 < 1_000, "{d2} decisions for 20000 ticks of wander");
        // it does turn now and then (about 1% of decisions start a turn)
        let turning = c1.iter().filter(|c| c[2] != 0.0).count();
        assert!(turning > 200 && turning < 4_000, "{turning} turning ticks");
    }

    #[test]
    fn greedy_gives_up_a_chase_that_never_comes_into_sight() {
        let mut obs = [0.0f32; OBS_LEN];
        // an undetected landmark 5.5 m ahead that never comes into line of sight
        obs[CH_UNDETECTED * GRID * GRID + 9 * GRID + 14] = 1.0;
        let scan = Scan::default();
        let mut g = GreedyPolicy::new(2);
        let mut chase = 0;
        for _ in 0..GREEDY_CHASE_LIMIT {
            let a = g
                .decide(&sensed(&obs, &scan, 0), ActionMask::default())
                .unwrap();
            assert_eq!(a.hold, 1, "a chase decides every tick");
            chase += usize::from(a.rotate.abs() > 0.0 || a.right != 0.0);
        }
        assert!(chase > 0, "it turned toward the landmark");
        // given up: wander straight ahead, holding, with the landmark ignored
        let a = g
            .decide(&sensed(&obs, &scan, 0), ActionMask::default())
            .unwrap();
        assert!(a.hold > 1 && a.hold <= GREEDY_GIVE_UP_TICKS, "{a:?}");
        assert!(!a.wake.landmark_enters_range);
        assert_eq!(g.stats()["chases_given_up"], 1);
        // after the wander it chases again
        let a = g
            .decide(
                &Sensed {
                    obs: &obs,
                    scan: &scan,
                    undetected_in_sight: 0,
                    elapsed: GREEDY_GIVE_UP_TICKS,
                },
                ActionMask::default(),
            )
            .unwrap();
        assert_eq!(a.hold, 1, "{a:?}");
        // an undetected landmark in sight is observed at once
        let a = g
            .decide(&sensed(&obs, &scan, 1), ActionMask::default())
            .unwrap();
        assert!(a.observe);
    }
}
