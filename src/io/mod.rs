//! File formats: tensors (safetensors, npy), JIGSAWS kinematics, transcriptions and features,
//! video frames, and the outputs (CSV, JSON, transcription, ribbon PNG).

pub mod tensors;
