//! The offline side of the pipeline: synthetic data sets on disk, HAPTR2 training in burn,
//! export to ONNX, and evaluation through tract. Only this crate links burn.

pub mod commands;
pub mod haptr2;
pub mod onnx_export;
pub mod train;
