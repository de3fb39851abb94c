//! Finding and loading ONNX Runtime (`ort` with `load-dynamic`).
//!
//! The library is resolved here, at start-up, so that a missing library is a
//! clear error instead of `ort`'s lazy-path panic:
//!
//! 1. `ORT_DYLIB_PATH`, when set (it must name an existing file);
//! 2. else the project's own Python environment:
//!    `.venv/lib/python3.*/site-packages/onnxruntime/capi/libonnxruntime.so.1.31.1`
//!    in the repository root, searched upwards from the current directory and
//!    from the executable's directory;
//! 3. else [`RuntimeError::NotFound`], whose message says how to get it.
//!
//! `ort` allows one environment per process, so [`environment`] builds it once
//! and hands out clones.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// The ONNX Runtime release the agent is built against (`ort` 2.0.0-rc.15, API 31).
pub const ORT_VERSION: &str = "1.31.1";
/// File name of the library inside the PyPI wheel.
pub const ORT_LIB_FILE: &str = "libonnxruntime.so.1.31.1";
/// The environment variable that overrides the search.
pub const ORT_ENV_VAR: &str = "ORT_DYLIB_PATH";

/// Where the library was found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LibrarySource {
    /// From `ORT_DYLIB_PATH`.
    EnvVar,
    /// From the project's `.venv`.
    ProjectVenv,
}

/// Errors finding or loading ONNX Runtime.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(
        "ONNX Runtime {ORT_VERSION} not found: {ORT_ENV_VAR} is not set and no \
         .venv/lib/python3.*/site-packages/onnxruntime/capi/{ORT_LIB_FILE} exists in a directory above {searched}.\n\
         To get it, run `scripts/setup-python.sh` in the repository (it creates .venv with onnxruntime=={ORT_VERSION} \
         and prints the library path), or `pip install onnxruntime=={ORT_VERSION}` into any Python 3.11 and set \
         {ORT_ENV_VAR}=<site-packages>/onnxruntime/capi/{ORT_LIB_FILE}"
    )]
    NotFound { searched: String },
    #[error(
        "{ORT_ENV_VAR}={path} does not name a file. Point it at {ORT_LIB_FILE} (from the PyPI wheel onnxruntime=={ORT_VERSION}, \
         e.g. the path `scripts/setup-python.sh` prints), or unset it to use the project's .venv"
    )]
    EnvVarMissingFile { path: PathBuf },
    #[error(
        "loading ONNX Runtime from {path} failed (the agent needs onnxruntime=={ORT_VERSION}: \
         run `scripts/setup-python.sh`, or `pip install onnxruntime=={ORT_VERSION}` and set {ORT_ENV_VAR})"
    )]
    Load {
        path: PathBuf,
        #[source]
        source: ort::LoadDynamicError,
    },
    #[error("creating the ONNX Runtime environment failed")]
    Environment(#[source] ort::Error),
}

/// Resolves the library from the process's environment variable, current
/// directory and executable directory.
pub fn resolve_library() -> Result<(PathBuf, LibrarySource), RuntimeError> {
    let mut starts = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        starts.push(cwd);
    }
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        starts.push(dir.to_path_buf());
    }
    resolve_library_from(std::env::var_os(ORT_ENV_VAR), &starts)
}

/// [`resolve_library`] with explicit inputs (for tests).
pub fn resolve_library_from(
    env_var: Option<OsString>,
    starts: &[PathBuf],
) -> Result<(PathBuf, LibrarySource), RuntimeError> {
    if let Some(v) = env_var.filter(|v| !v.is_empty()) {
        let path = PathBuf::from(v);
        return if path.is_file() {
            Ok((path, LibrarySource::EnvVar))
        } else {
            Err(RuntimeError::EnvVarMissingFile { path })
        };
    }
    for start in starts {
        for dir in start.ancestors() {
            if let Some(lib) = venv_library(dir) {
                return Ok((lib, LibrarySource::ProjectVenv));
            }
        }
    }
    let mut shown: Vec<String> = Vec::new();
    for p in starts {
        let p = p.display().to_string();
        if !shown.contains(&p) {
            shown.push(p);
        }
    }
    let searched = shown.join(" or ");
    Err(RuntimeError::NotFound {
        searched: if searched.is_empty() {
            "(nowhere: no current or executable directory)".into()
        } else {
            searched
        },
    })
}

/// `<dir>/.venv/lib/python3.*/site-packages/onnxruntime/capi/libonnxruntime.so.1.31.1`, if present.
fn venv_library(dir: &Path) -> Option<PathBuf> {
    let lib = dir.join(".venv").join("lib");
    // The common case first, then any other python3.* folder.
    let direct = lib
        .join("python3.11")
        .join("site-packages/onnxruntime/capi")
        .join(ORT_LIB_FILE);
    if direct.is_file() {
        return Some(direct);
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(&lib)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("python3"))
        })
        .collect();
    entries.sort();
    entries
        .into_iter()
        .map(|p| p.join("site-packages/onnxruntime/capi").join(ORT_LIB_FILE))
        .find(|p| p.is_file())
}

static ENV: OnceLock<ort::environment::Environment> = OnceLock::new();
static INIT: Mutex<()> = Mutex::new(());

/// The process's ONNX Runtime environment, loading the library on first use
/// (resolved with [`resolve_library`]).
pub fn environment() -> Result<ort::environment::Environment, RuntimeError> {
    if let Some(env) = ENV.get() {
        return Ok(env.clone());
    }
    let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(env) = ENV.get() {
        return Ok(env.clone());
    }
    let (path, source) = resolve_library()?;
    let builder = ort::init_from(&path).map_err(|source| RuntimeError::Load {
        path: path.clone(),
        source,
    })?;
    let env = builder
        .with_name("lcx-agent")
        .build()
        .map_err(RuntimeError::Environment)?;
    tracing::info!(path = %path.display(), ?source, "loaded ONNX Runtime");
    let _ = ENV.set(env.clone());
    Ok(env)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn not_found_says_how_to_get_it() {
        let dir = tempfile::tempdir().unwrap();
        let err = resolve_library_from(None, &[dir.path().to_path_buf()]).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, RuntimeError::NotFound { .. }));
        assert!(msg.contains("scripts/setup-python.sh"), "{msg}");
        assert!(msg.contains("pip install onnxruntime==1.31.1"), "{msg}");
        assert!(msg.contains("ORT_DYLIB_PATH"), "{msg}");
    }

    #[test]
    fn env_var_must_name_a_file() {
        let err =
            resolve_library_from(Some("/nonexistent/libonnxruntime.so".into()), &[]).unwrap_err();
        assert!(matches!(err, RuntimeError::EnvVarMissingFile { .. }));
        assert!(err.to_string().contains("/nonexistent/libonnxruntime.so"));
    }

    #[test]
    fn finds_a_venv_above_the_start() {
        let dir = tempfile::tempdir().unwrap();
        let capi = dir
            .path()
            .join(".venv/lib/python3.12/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        std::fs::write(capi.join(ORT_LIB_FILE), b"").unwrap();
        let deep = dir.path().join("a/b/c");
        std::fs::create_dir_all(&deep).unwrap();
        let (p, src) = resolve_library_from(None, &[deep]).unwrap();
        assert_eq!(src, LibrarySource::ProjectVenv);
        assert_eq!(p, capi.join(ORT_LIB_FILE));
        // the variable wins
        let (p2, src2) = resolve_library_from(Some(p.clone().into_os_string()), &[]).unwrap();
        assert_eq!((p2, src2), (p, LibrarySource::EnvVar));
    }
}
