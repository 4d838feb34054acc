//! The offline side of the pipeline: synthetic data sets on disk, network training in burn
//! (HAPTR2, HAPTR, TCN, CNN-RNN) with export to ONNX, fitting of the classical baselines (DTW-KNN,
//! ROCKET, MiniRocket), and evaluation through the classifier's runtime. Only this crate links
//! burn.

pub mod attention_kernel;
pub mod augment;
pub mod bench;
pub mod classical;
pub mod cnn_rnn;
pub mod cv;
pub mod data_digest;
pub mod dropout;
pub mod evaluation;
pub mod fit;
pub mod fused_attention;
pub mod fused_gelu;
pub mod haptr2;
pub mod model_args;
pub mod network;
pub mod onnx_export;
pub mod onnx_import;
pub mod paper;
pub mod params;
pub mod plots;
pub mod python_child;
pub mod ridge;
pub mod rocket_columns;
pub mod synth;
pub mod table;
pub mod tcn;
pub mod train;
pub mod training_bench;
