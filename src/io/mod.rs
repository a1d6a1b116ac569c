//! File formats: tensors (safetensors, npy), JIGSAWS kinematics, transcriptions and features,
//! the dataset layout, video frames, and the outputs (CSV, JSON, transcription, ribbon PNG).
//! Every input is read under a size cap ([`read`]).

pub mod features;
pub mod frames;
pub mod jigsaws;
pub mod json;
pub mod kinematics;
pub mod live;
pub mod outputs;
pub mod read;
pub mod ribbon;
pub mod tensors;
pub mod transcription;
