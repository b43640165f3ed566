//! The ONNX Runtime backend for a test binary: the vendored library, installed by
//! `scripts/vendor-onnxruntime` when it is missing (as `.ci/run` does first).

use reforest_agent::onnx_policy::Backend;

pub fn vendored() -> Backend {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        if !root.join("vendor/onnxruntime-1.31.1").is_dir() {
            let status = std::process::Command::new("bash")
                .arg(root.join("scripts/vendor-onnxruntime"))
                .status()
                .expect("scripts/vendor-onnxruntime runs");
            assert!(status.success(), "installing ONNX Runtime from PyPI failed");
        }
    });
    Backend::OnnxRuntime
}
