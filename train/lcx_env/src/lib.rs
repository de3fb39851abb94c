//! Python bindings of the LCX batched training environment (`lcx_sim::BatchedEnv`)
//! and of its curriculum scheduler (`lcx_sim::Curriculum`).
//!
//! Arrays cross the boundary as numpy arrays in one copy each way; the GIL
//! is released while the worlds are stepped (`Python::detach`).
//!
//! The defaults live in Rust and nowhere else: the world preset
//! (`lcx_proto::preset::WorldPreset::default`, exported as
//! `default_preset()`, every named preset as `presets()`) and the reward
//! weights (`lcx_sim::RewardConfig::default`, exported as
//! `default_reward()`). `BatchedEnv`'s arguments for them take `None`
//! for "the default".

use lcx_proto::preset::WorldPreset;
use lcx_proto::sensor::{
    AGENT_RADIUS, CELL_SIZE_M, CH_AGENT, CH_DETECTED, CH_OBSTACLE, CH_UNDETECTED, CHANNELS, GRID,
    OBS_LEN, SENSOR_RANGE, cell_centre,
};
use lcx_sim::{
    BatchedEnv as SimEnv, Curriculum, CurriculumConfig, EnvConfig, ObstacleSpec, RewardConfig,
    ScenarioConfig, StageParams, WorldConfig,
};
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn sim_err(e: lcx_sim::SimError) -> PyErr {
    // Python shows one message: this error and its causes, each once.
    PyValueError::new_err(lcx_proto::error_text(&e))
}

/// An `f32` as the `f64` of its shortest decimal (`-0.2`, not
/// `-0.20000000298023224`), so Python sees the number written in Rust.
fn py_float(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

fn preset_dict<'py>(py: Python<'py>, p: WorldPreset) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("drive", p.drive.name())?;
    d.set_item("encoder", p.encoder.name())?;
    Ok(d)
}

/// The world preset a `BatchedEnv` gets without `drive` / `encoder`:
/// `{"drive": ..., "encoder": ...}` (`lcx_proto::preset::WorldPreset::default`).
#[pyfunction]
fn default_preset(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    preset_dict(py, WorldPreset::default())
}

/// Every named world preset: `{"paper": {"drive": ..., "encoder": ...},
/// "bounded": {...}}` (`lcx_proto::preset::WorldPreset::PAPER`, `BOUNDED`).
#[pyfunction]
fn presets(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("paper", preset_dict(py, WorldPreset::PAPER)?)?;
    d.set_item("bounded", preset_dict(py, WorldPreset::BOUNDED)?)?;
    Ok(d)
}

/// The reward weights a `BatchedEnv` gets by default
/// (`lcx_sim::RewardConfig::default`, docs/design.md#7-reward), under its
/// keyword names: `simplex_weights` (a list of 3), `comm`, `collision`,
/// `completion`, `per_step`, `completion_fraction`.
#[pyfunction]
fn default_reward(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let r = RewardConfig::default();
    let d = PyDict::new(py);
    d.set_item(
        "simplex_weights",
        r.simplex.iter().map(|&w| py_float(w)).collect::<Vec<f64>>(),
    )?;
    d.set_item("comm", py_float(r.comm))?;
    d.set_item("collision", py_float(r.collision))?;
    d.set_item("completion", py_float(r.completion))?;
    d.set_item("per_step", py_float(r.per_step))?;
    d.set_item("completion_fraction", py_float(r.completion_fraction))?;
    Ok(d)
}

/// `base` with the keyword arguments that were given.
struct RewardArgs {
    simplex_weights: Option<[f32; 3]>,
    comm: Option<f32>,
    collision: Option<f32>,
    completion: Option<f32>,
    per_step: Option<f32>,
    completion_fraction: Option<f32>,
}

impl RewardArgs {
    fn over(self, base: RewardConfig) -> RewardConfig {
        RewardConfig {
            simplex: self.simplex_weights.unwrap_or(base.simplex),
            comm: self.comm.unwrap_or(base.comm),
            collision: self.collision.unwrap_or(base.collision),
            completion: self.completion.unwrap_or(base.completion),
            per_step: self.per_step.unwrap_or(base.per_step),
            completion_fraction: self.completion_fraction.unwrap_or(base.completion_fraction),
        }
    }
}

/// The preset named by `drive` and `encoder`, each `None` for the default's.
fn preset_from(drive: Option<&str>, encoder: Option<&str>) -> PyResult<WorldPreset> {
    let mut p = WorldPreset::default();
    if let Some(d) = drive {
        p.drive = d
            .parse()
            .map_err(|e: lcx_proto::drive::UnknownDrive| PyValueError::new_err(e.to_string()))?;
    }
    if let Some(e) = encoder {
        p.encoder = e
            .parse()
            .map_err(|e: lcx_proto::grid_sensor::UnknownLayout| {
                PyValueError::new_err(e.to_string())
            })?;
    }
    Ok(p)
}

fn stage_dict<'py>(py: Python<'py>, p: StageParams) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("stage", p.stage)?;
    d.set_item("obstacles", p.obstacles)?;
    d.set_item("destroy", p.destroy)?;
    Ok(d)
}

/// The three-stage curriculum of docs/design.md#8-curriculum (the sim's scheduler itself).
#[pyclass(name = "Curriculum", module = "lcx_env")]
struct PyCurriculum {
    inner: Curriculum,
}

#[pymethods]
impl PyCurriculum {
    #[new]
    #[pyo3(signature = (stage_decisions=1_000_000, n_o=25, n_l=5, max_obstacles=15, p_start=0.05, p_step=0.05, p_max=0.5))]
    fn new(
        stage_decisions: u64,
        n_o: u64,
        n_l: u64,
        max_obstacles: usize,
        p_start: f32,
        p_step: f32,
        p_max: f32,
    ) -> Self {
        PyCurriculum {
            inner: Curriculum::new(CurriculumConfig {
                stage_decisions,
                n_o,
                n_l,
                max_obstacles,
                p_start,
                p_step,
                p_max,
            }),
        }
    }
    /// Parameters for episodes starting now: {stage, obstacles, destroy}.
    fn current<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        stage_dict(py, self.inner.current())
    }
    fn advance_to<'py>(
        &mut self,
        py: Python<'py>,
        total_decisions: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        stage_dict(py, self.inner.advance_to(total_decisions))
    }
    fn episode_finished<'py>(
        &mut self,
        py: Python<'py>,
        total_decisions: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        stage_dict(py, self.inner.episode_finished(total_decisions))
    }
    #[getter]
    fn episodes(&self) -> u64 {
        self.inner.episodes()
    }
}

/// M worlds x N agents, stepped one decision (5 physics steps) at a time.
///
/// Agents are flattened world-major: row `w * agents + a`.
#[pyclass(name = "BatchedEnv", module = "lcx_env")]
struct PyBatchedEnv {
    env: SimEnv,
    motion: Vec<f32>,
    observe: Vec<u8>,
}

impl PyBatchedEnv {
    fn obs_array<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray4<f32>>> {
        let k = self.env.num_worlds() * self.env.num_agents();
        PyArray1::from_slice(py, self.env.observations()).reshape([k, CHANNELS, GRID, GRID])
    }

    fn per_agent_flags(&self, flags: &[bool]) -> Vec<bool> {
        let n = self.env.num_agents();
        flags
            .iter()
            .flat_map(|&f| std::iter::repeat_n(f, n))
            .collect()
    }

    fn info_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.env.num_worlds();
        let d = PyDict::new(py);
        let infos: Vec<_> = (0..m).map(|w| self.env.info(w)).collect();
        d.set_item(
            "group_rewards",
            PyArray1::from_slice(py, self.env.group_rewards()),
        )?;
        d.set_item(
            "reset",
            PyArray1::from_vec(py, infos.iter().map(|i| i.reset).collect()),
        )?;
        d.set_item(
            "episode",
            PyArray1::from_vec(py, infos.iter().map(|i| i.episode).collect()),
        )?;
        d.set_item(
            "seed",
            PyArray1::from_vec(py, infos.iter().map(|i| i.seed).collect()),
        )?;
        d.set_item(
            "steps",
            PyArray1::from_vec(py, infos.iter().map(|i| i.steps).collect()),
        )?;
        let counts: Vec<Vec<u64>> = infos.iter().map(|i| i.counts.to_vec()).collect();
        d.set_item(
            "counts",
            PyArray2::from_vec2(py, &counts).map_err(|e| PyRuntimeError::new_err(e.to_string()))?,
        )?;
        d.set_item(
            "observations",
            PyArray1::from_vec(py, infos.iter().map(|i| i.observations).collect()),
        )?;
        d.set_item(
            "alive_landmarks",
            PyArray1::from_vec(py, infos.iter().map(|i| i.alive_landmarks as u64).collect()),
        )?;
        d.set_item(
            "collisions",
            PyArray1::from_vec(py, infos.iter().map(|i| i.collisions).collect()),
        )?;
        d.set_item(
            "obstacles",
            PyArray1::from_vec(py, infos.iter().map(|i| i.obstacles as u64).collect()),
        )?;
        d.set_item(
            "destroy",
            PyArray1::from_vec(py, infos.iter().map(|i| i.destroy).collect()),
        )?;
        d.set_item(
            "episode_return",
            PyArray1::from_vec(py, infos.iter().map(|i| i.episode_return).collect()),
        )?;
        d.set_item("total_decisions", self.env.total_decisions())?;
        if let Some(c) = self.env.curriculum() {
            let cd = stage_dict(py, c.current())?;
            cd.set_item("episodes", c.episodes())?;
            d.set_item("curriculum", cd)?;
        }
        Ok(d)
    }
}

#[pymethods]
impl PyBatchedEnv {
    /// Build M worlds x N agents and reset them with `seed`.
    ///
    /// `obstacles` and `destroy` (p_l) apply when no curriculum is set;
    /// `curriculum` is a dict of `Curriculum` keyword arguments (or None).
    /// The reward weights and the world preset (`drive`, `encoder`) left at
    /// None are the Rust defaults: `default_reward()`, `default_preset()`.
    #[new]
    #[pyo3(signature = (worlds=1, agents=4, seed=0, obstacles=0, destroy=0.0, *, max_steps=20_000, threads=1,
        curriculum=None, simplex_weights=None, comm=None, collision=None, completion=None,
        per_step=None, completion_fraction=None, arena=None, footprints=None, drive=None, encoder=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        worlds: usize,
        agents: usize,
        seed: u64,
        obstacles: usize,
        destroy: f32,
        max_steps: u64,
        threads: usize,
        curriculum: Option<&Bound<'_, PyDict>>,
        simplex_weights: Option<[f32; 3]>,
        comm: Option<f32>,
        collision: Option<f32>,
        completion: Option<f32>,
        per_step: Option<f32>,
        completion_fraction: Option<f32>,
        arena: Option<(f32, f32, f32, f32)>,
        footprints: Option<Vec<f32>>,
        drive: Option<&str>,
        encoder: Option<&str>,
    ) -> PyResult<Self> {
        let preset = preset_from(drive, encoder)?;
        let reward = RewardArgs {
            simplex_weights,
            comm,
            collision,
            completion,
            per_step,
            completion_fraction,
        }
        .over(RewardConfig::default());
        let mut scenario = ScenarioConfig {
            obstacles: ObstacleSpec::Count(obstacles),
            destroy,
            agents,
            ..Default::default()
        };
        if let Some((x_min, y_min, x_max, y_max)) = arena {
            scenario.arena = lcx_proto::sim_api::Rect {
                x_min,
                y_min,
                x_max,
                y_max,
            };
        }
        if let Some(f) = footprints {
            scenario.footprints = f;
        }
        let cfg = EnvConfig {
            worlds,
            agents,
            scenario,
            world: WorldConfig::with_preset(preset),
            reward,
            max_steps,
            threads,
        };
        let mut env = SimEnv::new(cfg).map_err(sim_err)?;
        if let Some(c) = curriculum {
            let mut cc = CurriculumConfig::default();
            for (k, v) in c.iter() {
                let k: String = k.extract()?;
                match k.as_str() {
                    "stage_decisions" => cc.stage_decisions = v.extract()?,
                    "n_o" => cc.n_o = v.extract()?,
                    "n_l" => cc.n_l = v.extract()?,
                    "max_obstacles" => cc.max_obstacles = v.extract()?,
                    "p_start" => cc.p_start = v.extract()?,
                    "p_step" => cc.p_step = v.extract()?,
                    "p_max" => cc.p_max = v.extract()?,
                    other => {
                        return Err(PyValueError::new_err(format!(
                            "unknown curriculum key {other:?}"
                        )));
                    }
                }
            }
            env.set_curriculum(Some(Curriculum::new(cc)));
        }
        env.reset(seed).map_err(sim_err)?;
        let k = worlds * agents;
        Ok(PyBatchedEnv {
            env,
            motion: vec![0.0; 3 * k],
            observe: vec![0; k],
        })
    }

    #[getter]
    fn worlds(&self) -> usize {
        self.env.num_worlds()
    }
    #[getter]
    fn agents(&self) -> usize {
        self.env.num_agents()
    }
    #[getter]
    fn obs_shape(&self) -> (usize, usize, usize) {
        (CHANNELS, GRID, GRID)
    }
    #[getter]
    fn total_decisions(&self) -> u64 {
        self.env.total_decisions()
    }
    /// Ground-truth poses, float32 [worlds * agents, 3]: x, y (metres,
    /// world frame) and heading (radians). For tests and plots: a policy
    /// sees only its grid.
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (m, n) = (self.env.num_worlds(), self.env.num_agents());
        let xy: Vec<f32> = (0..m * n)
            .flat_map(|i| {
                let p = self.env.world(i / n).pose(i % n);
                [p.x, p.y, p.theta]
            })
            .collect();
        PyArray1::from_vec(py, xy).reshape([m * n, 3])
    }

    /// Reset every world with maps derived from `seed`; returns obs [M*N, 4, 30, 30].
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<Bound<'py, numpy::PyArray4<f32>>> {
        let env = &mut self.env;
        py.detach(|| env.reset(seed).map(|_| ())).map_err(sim_err)?;
        self.obs_array(py)
    }

    /// One decision for every world.
    ///
    /// `actions_cont` float32 [M*N, 3] (forward, right, rotate; clamped to
    /// [-1, 1]), `actions_disc` integer [M*N] (nonzero = observe and
    /// communicate now). Returns `(obs [M*N,4,30,30] float32, rewards [M*N]
    /// float32 (individual), terminations [M*N] bool, truncations [M*N] bool,
    /// info dict of per-world arrays)`; `info["group_rewards"]` [M] is the
    /// group reward of each world's agents. A world that ended is reset on
    /// the next call (its actions are ignored, `info["reset"][w]` is True).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions_cont: PyReadonlyArray2<'py, f32>,
        actions_disc: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, numpy::PyArray4<f32>>,
        Bound<'py, PyArray1<f32>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyDict>,
    )> {
        let k = self.env.num_worlds() * self.env.num_agents();
        if actions_cont.shape() != [k, 3] {
            return Err(PyValueError::new_err(format!(
                "actions_cont must have shape [{k}, 3], got {:?}",
                actions_cont.shape()
            )));
        }
        match actions_cont.as_slice() {
            Ok(s) => self.motion.copy_from_slice(s),
            Err(_) => {
                let a = actions_cont.as_array();
                for (dst, src) in self.motion.iter_mut().zip(a.iter()) {
                    *dst = *src;
                }
            }
        }
        // accept any integer or bool dtype: convert through numpy once
        let np = py.import("numpy")?;
        let disc = np.call_method1("ascontiguousarray", (actions_disc, "uint8"))?;
        let disc: PyReadonlyArray1<'py, u8> = disc.call_method1("reshape", (-1,))?.extract()?;
        if disc.len() != k {
            return Err(PyValueError::new_err(format!(
                "actions_disc must have {k} entries, got {}",
                disc.len()
            )));
        }
        self.observe.copy_from_slice(disc.as_slice()?);
        let (env, motion, observe) = (&mut self.env, &self.motion, &self.observe);
        py.detach(|| env.step_arrays(motion, observe))
            .map_err(sim_err)?;
        let obs = self.obs_array(py)?;
        let rew = PyArray1::from_slice(py, self.env.rewards());
        let term = PyArray1::from_vec(py, self.per_agent_flags(self.env.terminations()));
        let trunc = PyArray1::from_vec(py, self.per_agent_flags(self.env.truncations()));
        Ok((obs, rew, term, trunc, self.info_dict(py)?))
    }

    /// Per-world info of the current state (same dict as `step`'s).
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.info_dict(py)
    }

    /// Obstacle count and p_l of episodes that start from now on (for a
    /// curriculum driven from Python; without an env curriculum). A world
    /// that finished in the last step gets its new map at the next `step`,
    /// so calling this between the two applies it to that episode.
    fn set_stage(&mut self, obstacles: usize, destroy: f32) -> PyResult<()> {
        let mut s = self.env.config().scenario.clone();
        s.obstacles = ObstacleSpec::Count(obstacles);
        s.destroy = destroy;
        self.env.set_scenario(s).map_err(sim_err)
    }

    /// Current observations [M*N, 4, 30, 30].
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray4<f32>>> {
        self.obs_array(py)
    }

    /// Curriculum parameters for new episodes, or None without a curriculum.
    fn curriculum<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        match self.env.curriculum() {
            Some(c) => {
                let d = stage_dict(py, c.current())?;
                d.set_item("episodes", c.episodes())?;
                Ok(Some(d))
            }
            None => Ok(None),
        }
    }
}

/// Body-frame centres of the grid's cells, row-major: float32 [GRID * GRID, 2],
/// (forward, left) in metres, as the encoder places them
/// (`lcx_proto::sensor::cell_centre`).
#[pyfunction]
fn cell_centres(py: Python<'_>) -> PyResult<Bound<'_, PyArray2<f32>>> {
    let xy: Vec<f32> = (0..GRID * GRID)
        .flat_map(|i| {
            let (x, y) = cell_centre(i / GRID, i % GRID);
            [x, y]
        })
        .collect();
    PyArray1::from_vec(py, xy).reshape([GRID * GRID, 2])
}

/// The Betti numbers of a simplicial complex over Z/2, as the LCX server
/// computes them (`lcx_proto::homology`, incrementally, faces first).
/// `simplices`: every simplex once, each 1 to 3 distinct landmark ids, closed
/// under faces, in any order. Returns a dict with b0, b1, b2 and
/// euler_characteristic.
#[pyfunction]
fn betti<'py>(py: Python<'py>, simplices: Vec<Vec<u32>>) -> PyResult<Bound<'py, PyDict>> {
    use lcx_proto::Simplex;
    use std::collections::HashSet;
    let mut parsed = Vec::with_capacity(simplices.len());
    for ids in &simplices {
        let s = Simplex::from_ids(ids).map_err(|e| PyValueError::new_err(e.to_string()))?;
        parsed.push(s);
    }
    let members: HashSet<Simplex> = parsed.iter().copied().collect();
    if members.len() != parsed.len() {
        return Err(PyValueError::new_err("a simplex is listed twice"));
    }
    if let Some((s, f)) = parsed.iter().find_map(|s| {
        s.facets()
            .into_iter()
            .find(|f| !members.contains(f))
            .map(|f| (s, f))
    }) {
        return Err(PyValueError::new_err(format!(
            "not closed under faces: {:?} lacks its face {:?}",
            s.ids(),
            f.ids()
        )));
    }
    // Faces first (vertices, then edges, then triangles, each in the given
    // order), fed as a replica is: the server's own complex code.
    parsed.sort_by_key(Simplex::dim);
    let mut complex = lcx_proto::LandmarkComplex::new();
    let delta = lcx_proto::Delta {
        from: 0,
        to: parsed.len() as u64,
        simplices: parsed,
    };
    complex
        .apply_delta(&delta)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let b = complex.betti().expect("a new complex keeps its homology");
    let d = PyDict::new(py);
    d.set_item("b0", b.b0)?;
    d.set_item("b1", b.b1)?;
    d.set_item("b2", b.b2)?;
    d.set_item("euler_characteristic", b.euler_characteristic)?;
    Ok(d)
}

#[pymodule]
fn _lcx_env(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBatchedEnv>()?;
    m.add_class::<PyCurriculum>()?;
    // the encoder's constants (lcx_proto::sensor), so that Python never restates them
    m.add("OBS_LEN", OBS_LEN)?;
    m.add("OBS_SHAPE", (CHANNELS, GRID, GRID))?;
    m.add("GRID", GRID)?;
    m.add("CHANNELS", CHANNELS)?;
    m.add("CH_UNDETECTED", CH_UNDETECTED)?;
    m.add("CH_AGENT", CH_AGENT)?;
    m.add("CH_OBSTACLE", CH_OBSTACLE)?;
    m.add("CH_DETECTED", CH_DETECTED)?;
    m.add("SENSOR_RANGE", SENSOR_RANGE)?;
    m.add("AGENT_RADIUS", AGENT_RADIUS)?;
    m.add("CELL_SIZE_M", CELL_SIZE_M)?;
    m.add_function(wrap_pyfunction!(cell_centres, m)?)?;
    m.add_function(wrap_pyfunction!(default_preset, m)?)?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(default_reward, m)?)?;
    m.add_function(wrap_pyfunction!(betti, m)?)?;
    Ok(())
}
