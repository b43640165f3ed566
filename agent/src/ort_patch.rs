//! Stops `ort` 2.0.0-rc.14 leaking one `OrtTypeInfo` per output tensor of every run.
//!
//! Found by running one policy for 100,000 decisions (agent/tests/memory_*.rs guard it).
//! `Value::from_session_output_ptr` (ort `src/value/mod.rs:372`, also `from_ptr` and
//! `from_ptr_nodrop`) calls `GetTypeInfo` on each output, then, for a tensor, reads the type
//! through `GetTensorElementTypeAndShapeDataReference` instead (the `api-24` path) and never
//! calls `ReleaseTypeInfo`; only the non-tensor branch (`ValueType::from_type_info`) releases
//! it. Every `Session::run` thus leaked one type info per output: a boxed shape on tract
//! (0.65 KB a decision with this interface's 8 outputs), an `OrtTypeInfo` on ONNX Runtime
//! (2.1 KB). Nothing we call can avoid that path on tract (every output goes through it;
//! preallocated outputs are ignored by ort-tract's `Run`), so the API table is patched once,
//! before `ort` gets it: for a tensor, `GetTypeInfo` hands back a placeholder that rc.14 never
//! reads nor releases; anything else goes to the backend's own function (and is released).
//! Tied to the exact `ort` version (`=2.0.0-rc.14` in the workspace): recheck on a bump.
#![allow(unsafe_code)]

use std::ffi::c_int;
use std::ptr::NonNull;
use std::sync::OnceLock;

use ort::sys::{OrtApi, OrtStatus, OrtStatusPtr, OrtTypeInfo, OrtValue};

type GetTypeInfo =
    unsafe extern "system" fn(*const OrtValue, *mut *mut OrtTypeInfo) -> OrtStatusPtr;
type IsTensor = unsafe extern "system" fn(*const OrtValue, *mut c_int) -> OrtStatusPtr;
type ReleaseStatus = unsafe extern "system" fn(*mut OrtStatus);
type ReleaseTypeInfo = unsafe extern "system" fn(*mut OrtTypeInfo);

/// The backend's own functions, from the one table patched.
struct Backend {
    get_type_info: GetTypeInfo,
    is_tensor: IsTensor,
    release_status: ReleaseStatus,
    release_type_info: ReleaseTypeInfo,
}

static BACKEND: OnceLock<Backend> = OnceLock::new();

/// What a tensor's `GetTypeInfo` hands back: never dereferenced, never freed.
fn placeholder() -> *mut OrtTypeInfo {
    NonNull::<OrtTypeInfo>::dangling().as_ptr()
}

/// `api` with `GetTypeInfo` replaced by [`get_type_info`], and `ReleaseTypeInfo` by
/// [`release_type_info`] (which ignores the placeholder, should a later `ort` release it).
/// Only the first table is patched (`ort` takes one per process; a later one is returned
/// as it is).
pub(crate) fn patch(mut api: OrtApi) -> OrtApi {
    let backend = Backend {
        get_type_info: api.GetTypeInfo,
        is_tensor: api.IsTensor,
        release_status: api.ReleaseStatus,
        release_type_info: api.ReleaseTypeInfo,
    };
    if BACKEND.set(backend).is_ok() {
        api.GetTypeInfo = get_type_info;
        api.ReleaseTypeInfo = release_type_info;
    }
    api
}

unsafe extern "system" fn release_type_info(info: *mut OrtTypeInfo) {
    let Some(backend) = BACKEND.get() else {
        unreachable!("installed only by `patch`, which fills BACKEND first");
    };
    if info != placeholder() {
        // SAFETY: a type info the backend made, released once, by the backend.
        unsafe { (backend.release_type_info)(info) }
    }
}

unsafe extern "system" fn get_type_info(
    value: *const OrtValue,
    out: *mut *mut OrtTypeInfo,
) -> OrtStatusPtr {
    let Some(backend) = BACKEND.get() else {
        unreachable!("installed only by `patch`, which fills BACKEND first");
    };
    let mut tensor: c_int = 0;
    // SAFETY: `value` is the live OrtValue ort passed in; `tensor` is a valid out pointer.
    let status = unsafe { (backend.is_tensor)(value, &mut tensor) };
    if status.0.is_null() && tensor != 0 {
        // SAFETY: `out` is ort's valid out pointer. For a tensor, rc.14's three callers
        // only check the pointer for null and never read it; a release is ignored.
        unsafe { *out = placeholder() };
        return OrtStatusPtr::default();
    }
    if !status.0.is_null() {
        // SAFETY: a status returned by the backend, released once, by the backend.
        unsafe { (backend.release_status)(status.0) };
    }
    // SAFETY: the backend's own function, with ort's arguments unchanged.
    unsafe { (backend.get_type_info)(value, out) }
}
