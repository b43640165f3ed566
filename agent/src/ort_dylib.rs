//! Loading ONNX Runtime at run time (the `onnxruntime` feature).
//!
//! `ort` is built with its `alternative-backend` feature so that tract can serve as the
//! default backend; in that mode `ort` takes its API table from [`ort::set_api`] instead of
//! loading a library itself. This module finds `libonnxruntime.so`, checks its version, and
//! hands its API table to `ort` (through [`crate::ort_patch`], which mends a leak in `ort`).
//! This module and `ort_patch` are the two places in the workspace with `unsafe` code: a
//! foreign library's entry points cannot be called otherwise.
#![allow(unsafe_code)]

use std::ffi::CStr;
use std::path::{Path, PathBuf};

/// The ONNX Runtime release the project vendors (`pip install --no-deps --target
/// vendor/onnxruntime-1.31.1 onnxruntime==1.31.1`, done by `scripts/vendor-onnxruntime`).
pub const VENDORED_VERSION: &str = "1.31.1";
/// The oldest ONNX Runtime whose C API has every function `ort` calls here (API 24).
const MIN_MINOR: u32 = 24;

fn vendored_relative() -> PathBuf {
    Path::new("vendor")
        .join(format!("onnxruntime-{VENDORED_VERSION}"))
        .join("onnxruntime/capi")
        .join(format!("libonnxruntime.so.{VENDORED_VERSION}"))
}

/// Where the library is looked for, in order: the vendored wheel under the current
/// directory, then in the workspace this binary was built from. `ORT_DYLIB_PATH`, when set,
/// is the only place looked at.
pub fn candidates() -> Vec<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return vec![PathBuf::from(p)];
    }
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    vec![vendored_relative(), workspace.join(vendored_relative())]
}

/// The first candidate that exists, or a sentence that says how to install it.
pub fn find_library() -> Result<PathBuf, String> {
    let candidates = candidates();
    if let Some(p) = candidates.iter().find(|p| p.is_file()) {
        return Ok(p.clone());
    }
    let looked: Vec<String> = candidates.iter().map(|p| p.display().to_string()).collect();
    Err(format!(
        "ONNX Runtime library not found (looked for {}); install it with `scripts/vendor-onnxruntime` (pip install --no-deps --target vendor/onnxruntime-{VENDORED_VERSION} onnxruntime=={VENDORED_VERSION}) or point ORT_DYLIB_PATH at libonnxruntime.so",
        looked.join(", ")
    ))
}

/// Loads the library at `path` and makes its C API `ort`'s backend for this process.
pub fn install(path: &Path) -> Result<(), String> {
    let shown = path.display();
    // SAFETY: loading a shared library runs its initialisers; ONNX Runtime's are sound to run
    // once per process, and this runs at most once (the caller holds the backend lock).
    let lib = unsafe { libloading::Library::new(path) }
        .map_err(|e| format!("cannot load ONNX Runtime from {shown}: {e}"))?;
    // SAFETY: `OrtGetApiBase` has this signature in every ONNX Runtime release.
    let get_base: libloading::Symbol<
        '_,
        unsafe extern "system" fn() -> *const ort::sys::OrtApiBase,
    > = unsafe { lib.get(b"OrtGetApiBase\0") }
        .map_err(|e| format!("{shown} is not ONNX Runtime (no OrtGetApiBase): {e}"))?;
    // SAFETY: the entry point takes no arguments and returns a static table or null.
    let base = unsafe { get_base() };
    if base.is_null() {
        return Err(format!("{shown}: OrtGetApiBase returned null"));
    }
    // SAFETY: `base` is a valid static table; the version string is static and NUL-terminated.
    let version = unsafe { CStr::from_ptr(((*base).GetVersionString)()) }
        .to_string_lossy()
        .into_owned();
    let mut parts = version.split('.').map(|p| p.parse::<u32>().unwrap_or(0));
    let (major, minor) = (parts.next().unwrap_or(0), parts.next().unwrap_or(0));
    if major == 1 && minor < MIN_MINOR {
        return Err(format!(
            "{shown} is ONNX Runtime {version}; this build needs 1.{MIN_MINOR} or newer (the vendored {VENDORED_VERSION} works)"
        ));
    }
    // SAFETY: `GetApi` returns a pointer to a static table for a supported version, else null.
    let api = unsafe { ((*base).GetApi)(ort::sys::ORT_API_VERSION) };
    if api.is_null() {
        return Err(format!(
            "{shown} (ONNX Runtime {version}) does not offer C API version {}",
            ort::sys::ORT_API_VERSION
        ));
    }
    // SAFETY: non-null, points at the library's static API table, which stays valid because
    // the library is never unloaded (below).
    let table = unsafe { (*api).clone() };
    // The table's function pointers point into the library: keep it loaded for the process.
    std::mem::forget(lib);
    // GetTypeInfo patched: ort rc.14 leaks the type info of every output tensor otherwise.
    ort::set_api(crate::ort_patch::patch(table));
    tracing::debug!(library = %shown, %version, "ONNX Runtime loaded");
    Ok(())
}
