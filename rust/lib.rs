//! effprof core: whitening and RobustICA, free of pyo3 so `cargo test` runs without Python.
#[cfg(feature = "python")]
mod python;
