//! `mrgnet._mrgnet`: the engine's library under Python. The package around it
//! (`python/mrgnet/__init__.py`) checks and converts the user's arrays once, with NumPy's own
//! rules, and hands this module contiguous float64 kinematics and float32 features; everything
//! else (reading a trial, placing its rows, running the model, the metrics) is the library's,
//! so a prediction here is the CLI's. The GPU work runs with the interpreter released.

use std::path::Path;
use std::sync::Arc;

use mrgnet::config::WeightsMeta;
use mrgnet::io::features::{read_features, Features};
use mrgnet::io::jigsaws::{
    trial_from_kinematics, trial_from_parts, trial_from_rgb_frames, Dataset, Trial,
};
use mrgnet::io::kinematics::{read_kinematics, Kinematics};
use mrgnet::io::transcription::read_transcription;
use mrgnet::metrics::TrialMetrics;
use mrgnet::model::{Session, Weights};
use mrgnet::report::{predict, Prediction as EnginePrediction};
use mrgnet::{Context, ContextOptions, Error};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray4, PyUntypedArrayMethods};
use pyo3::exceptions::{
    PyFileNotFoundError, PyOSError, PyPermissionError, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

mod live;

/// The engine's error as the Python exception a user expects, with its message (which names
/// the file, tensor or row).
fn py_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match &e {
        Error::Io { kind, .. } => match kind {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(msg),
            _ => PyOSError::new_err(msg),
        },
        Error::File { .. } | Error::Shape { .. } | Error::Usage(_) | Error::TooLarge { .. } => {
            PyValueError::new_err(msg)
        }
        Error::NoAdapter { .. }
        | Error::AdapterNotFound { .. }
        | Error::UnknownBackend(_)
        | Error::RequestDevice(_)
        | Error::Gpu(_) => PyRuntimeError::new_err(msg),
    }
}

pub(crate) trait OrPy<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> OrPy<T> for mrgnet::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(py_err)
    }
}

/// One device, shared by every model loaded on it.
#[pyclass(frozen, module = "mrgnet._mrgnet")]
struct Engine {
    ctx: Context,
}

#[pymethods]
impl Engine {
    #[new]
    #[pyo3(signature = (adapter=None, backend=None))]
    fn new(py: Python<'_>, adapter: Option<String>, backend: Option<String>) -> PyResult<Engine> {
        let env = ContextOptions::from_env();
        let opts = ContextOptions {
            adapter: adapter.or(env.adapter.clone()),
            backend: backend.or(env.backend.clone()),
            ..env
        };
        let ctx = py.detach(|| Context::new(&opts)).py()?;
        Ok(Engine { ctx })
    }

    /// The adapter picked, and why, in one sentence.
    #[getter]
    fn adapter(&self) -> String {
        self.ctx.describe()
    }

    /// The kernel family the GEMM-shaped work takes here: "gpu" or "cpu" (software adapters).
    #[getter]
    fn kernels(&self) -> &'static str {
        self.ctx.kernels.name()
    }

    /// How many devices this process has created (a check that models share this one).
    #[staticmethod]
    fn devices_created() -> u64 {
        mrgnet::gpu::context::devices_created()
    }

    /// A weights file written by the training tool, on this engine's device; a live model's
    /// runs and streams take the delay filter for a budget of `delay` seconds (default: its
    /// first).
    #[pyo3(signature = (path, delay=None))]
    fn load(&self, py: Python<'_>, path: &str, delay: Option<f64>) -> PyResult<Model> {
        let ctx = self.ctx.clone();
        let session = py
            .detach(|| {
                let w = Weights::load(Path::new(path))?;
                let mut s = Session::new(ctx, &w)?;
                if let Some(d) = delay {
                    s.set_delay(d)?;
                }
                Ok::<_, Error>(s)
            })
            .py()?;
        Ok(Model {
            session: Arc::new(session),
        })
    }
}

/// A loaded model: weights and pipelines over its engine's device.
#[pyclass(frozen, module = "mrgnet._mrgnet")]
struct Model {
    session: Arc<Session>,
}

/// The metadata a user asks for, as JSON (the package turns it into a dict).
fn info_json(meta: &WeightsMeta, path: &str) -> String {
    let v = meta.model.variant;
    let inputs = match (v.uses_video(), v.uses_kinematics()) {
        (true, true) => "features+kinematics",
        (true, false) => "features",
        _ => "kinematics",
    };
    serde_json::json!({
        "weights": path,
        "variant": v.name(),
        "inputs": inputs,
        "input_mode": format!("{:?}", meta.model.input_mode).to_lowercase(),
        "gestures": meta.gestures,
        "classes": meta.gestures.len(),
        "sample_rate_hz": meta.sample_rate_hz,
        "source_rate_hz": meta.source_rate_hz,
        "sample_stride": meta.sample_stride(),
        "feature_stride": meta.feature_stride(),
        "feature_dim": meta.model.feature_dim,
        "image_size": meta.model.image_size,
        "kinematics_columns": meta.kin_columns,
        "members": meta.members,
        "speeds": meta.speeds,
        "min_segment": meta.min_segment,
        "causal": meta.model.causal,
        "zero_delay": meta.model.zero_delay,
        "live": meta.model.causal,
        "delays": meta.delays.iter().map(|f| serde_json::json!({
            "seconds": f.seconds, "lookahead": f.lookahead, "window": f.window, "margin": f.margin,
        })).collect::<Vec<_>>(),
    })
    .to_string()
}

#[pymethods]
impl Model {
    #[getter]
    fn info_json(&self) -> String {
        info_json(&self.session.meta, &self.session.weights_path)
    }

    /// The delay, in seconds, of the filter this model's runs take (None: labels as the model
    /// gives them).
    #[getter]
    fn delay(&self) -> Option<f64> {
        self.session.delay().map(|f| f.seconds)
    }

    /// A trial of a JIGSAWS data folder, read and placed as `mrgnet predict --trial` does.
    #[pyo3(signature = (data_dir, task, name, split=None))]
    fn predict_trial(
        &self,
        py: Python<'_>,
        data_dir: &str,
        task: &str,
        name: &str,
        split: Option<usize>,
    ) -> PyResult<Prediction> {
        let s = self.session.clone();
        let p = py
            .detach(|| {
                let ds = Dataset::open(Path::new(data_dir), task)?;
                let k = ds.features_split(&s.meta, name, split)?;
                let trial = ds.load_trial(name, k, &s.meta)?;
                predict(&s, &trial)
            })
            .py()?;
        Ok(Prediction::from_engine(&self.session, p))
    }

    /// A frames-mode model's video as frames in memory, `[N, height, width, 3]` RGB bytes, one
    /// per 30 Hz frame (what a video decoder gives), each resized and normalised as `mrgnet
    /// predict --frames DIR` does its files'; kinematics `[N, columns]` float64 alongside.
    #[pyo3(signature = (frames, kinematics=None, name="arrays".to_string()))]
    fn predict_frames(
        &self,
        py: Python<'_>,
        frames: PyReadonlyArray4<'_, u8>,
        kinematics: Option<PyReadonlyArray2<'_, f64>>,
        name: String,
    ) -> PyResult<Prediction> {
        let shape = frames.shape();
        let (n, h, w) = (shape[0], shape[1], shape[2]);
        let rgb = frames
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?
            .to_vec();
        let kin = kinematics_of(kinematics)?;
        let s = self.session.clone();
        let p = py
            .detach(|| {
                if s.meta.model.input_mode != mrgnet::model::InputMode::Frames {
                    return Err(Error::usage(format!(
                        "frames: {} is a features-mode model; give features=[T, {}]",
                        s.weights_path, s.meta.model.feature_dim
                    )));
                }
                let trial = trial_from_rgb_frames(&name, &rgb, (n, h, w), kin.as_ref(), &s.meta)?;
                predict(&s, &trial)
            })
            .py()?;
        Ok(Prediction::from_engine(&self.session, p))
    }

    /// Arrays: kinematics `[N, columns]` float64, one row per 30 Hz frame; features
    /// `[T', dim]` float32 at the features' rate. Placed as `mrgnet predict`'s own files.
    #[pyo3(signature = (kinematics=None, features=None, name="arrays".to_string()))]
    fn predict_arrays(
        &self,
        py: Python<'_>,
        kinematics: Option<PyReadonlyArray2<'_, f64>>,
        features: Option<PyReadonlyArray2<'_, f32>>,
        name: String,
    ) -> PyResult<Prediction> {
        let kin = kinematics_of(kinematics)?;
        let feats = match features {
            Some(f) => {
                let (t, dim) = (f.shape()[0], f.shape()[1]);
                let data = f
                    .as_slice()
                    .map_err(|e| PyValueError::new_err(e.to_string()))?;
                Some(Features {
                    path: "features".into(),
                    t,
                    dim,
                    data: data.to_vec(),
                    frames: None,
                })
            }
            None => None,
        };
        let s = self.session.clone();
        let p = py
            .detach(|| {
                let trial = trial_of_arrays(&s.meta, &name, kin, feats)?;
                predict(&s, &trial)
            })
            .py()?;
        Ok(Prediction::from_engine(&self.session, p))
    }

    /// A live stream over this model (`mrgnet stream --stdin`'s), with the model's delay
    /// filter or the one for a budget of `delay` seconds.
    #[pyo3(signature = (delay=None))]
    fn stream(&self, py: Python<'_>, delay: Option<f64>) -> PyResult<live::LiveStream> {
        live::LiveStream::new(py, &self.session, delay)
    }

    /// `n` live streams in one batch (`Session::streams`): a push takes a frame for each.
    #[pyo3(signature = (n, delay=None))]
    fn streams(&self, py: Python<'_>, n: usize, delay: Option<f64>) -> PyResult<live::LiveStreams> {
        live::LiveStreams::new(py, &self.session, n, delay)
    }
}

/// The package's kinematics array as the engine's `Kinematics` (one row per 30 Hz frame).
fn kinematics_of(k: Option<PyReadonlyArray2<'_, f64>>) -> PyResult<Option<Kinematics>> {
    let Some(k) = k else { return Ok(None) };
    let columns = k.shape()[1];
    let rows = k
        .as_slice()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(Some(Kinematics {
        path: "kinematics".into(),
        columns,
        rows: rows.to_vec(),
    }))
}

/// A trial from arrays, as the CLI places a user's own files: features without frame numbers
/// start at frame 0, one row per feature stride; kinematics one row per frame.
fn trial_of_arrays(
    meta: &WeightsMeta,
    name: &str,
    kin: Option<Kinematics>,
    feats: Option<Features>,
) -> mrgnet::Result<Trial> {
    // The kinematics' columns and the features' size are checked where they become the
    // model's inputs.
    let v = meta.model.variant;
    match feats {
        Some(f) => trial_from_parts(name, f, kin.as_ref(), None, meta),
        None if v.uses_video() => Err(Error::usage(format!(
            "'{name}': this model needs video features (features=[T, {}])",
            meta.model.feature_dim
        ))),
        None => match &kin {
            Some(k) => trial_from_kinematics(name, k, None, meta),
            None => Err(Error::usage(format!(
                "'{name}': give kinematics=[N, {}]",
                meta.kin_columns
            ))),
        },
    }
}

/// What a prediction returns, in the CLI's `predictions.json` terms.
#[pyclass(frozen, module = "mrgnet._mrgnet")]
struct Prediction {
    #[pyo3(get)]
    trial: String,
    labels: Vec<i64>,
    probabilities: Vec<f32>,
    classes: usize,
    rows: Vec<i64>,
    #[pyo3(get)]
    gestures: Vec<String>,
    #[pyo3(get)]
    segments: Vec<(i64, i64, String)>,
    #[pyo3(get)]
    rate_hz: f64,
    metrics: Option<TrialMetrics>,
}

impl Prediction {
    fn from_engine(s: &Session, p: EnginePrediction) -> Prediction {
        let names = &s.meta.gestures;
        Prediction {
            trial: p.trial,
            labels: p.outputs.labels.iter().map(|&l| l as i64).collect(),
            gestures: p.outputs.labels.iter().map(|&l| names[l].clone()).collect(),
            probabilities: p.outputs.probs,
            classes: p.outputs.classes,
            rows: p.frames.iter().map(|&f| f as i64).collect(),
            segments: p
                .segments
                .iter()
                .map(|g| (g.start as i64, g.end as i64, g.gesture.clone()))
                .collect(),
            rate_hz: p.rate_hz,
            metrics: p.metrics,
        }
    }
}

fn metrics_dict<'py>(py: Python<'py>, m: &TrialMetrics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("accuracy", m.accuracy)?;
    d.set_item("edit", m.edit)?;
    d.set_item("f1_10", m.f1_10)?;
    d.set_item("f1_25", m.f1_25)?;
    d.set_item("f1_50", m.f1_50)?;
    Ok(d)
}

#[pymethods]
impl Prediction {
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        PyArray1::from_slice(py, &self.labels)
    }

    /// `[T, classes]` float32.
    #[getter]
    fn probabilities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let a = PyArray1::from_slice(py, &self.probabilities);
        Ok(a.reshape([self.labels.len(), self.classes])?.into_any())
    }

    /// The 30 Hz frame each label stands for.
    #[getter]
    fn rows<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        PyArray1::from_slice(py, &self.rows)
    }

    /// Accuracy, edit and F1@{10,25,50} against the trial's transcription, if it had one.
    #[getter]
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.metrics
            .as_ref()
            .map(|m| metrics_dict(py, m))
            .transpose()
    }
}

/// The metrics of labels against ground truth, as `mrgnet eval` computes them.
#[pyfunction]
fn metrics<'py>(
    py: Python<'py>,
    labels: Vec<usize>,
    truth: Vec<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let m = TrialMetrics::compute(&labels, &truth).py()?;
    metrics_dict(py, &m)
}

/// A trial's files read from a JIGSAWS data folder, as they are: kinematics `[N, columns]`,
/// the features of fold `split` with their frame numbers, the transcription's segments.
#[pyfunction]
#[pyo3(signature = (data_dir, task, name, split, columns=76))]
fn read_trial<'py>(
    py: Python<'py>,
    data_dir: &str,
    task: &str,
    name: &str,
    split: Option<usize>,
    columns: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let (kin, feats, truth, split) = py
        .detach(|| -> mrgnet::Result<_> {
            let ds = Dataset::open(Path::new(data_dir), task)?;
            let split = match split {
                Some(k) => k,
                None => ds.split_of(name)?,
            };
            let feats = read_features(&ds.features_path(split), Some(name))?;
            let kin = match ds.kinematics_path(name) {
                Some(p) => Some(read_kinematics(&p, columns)?),
                None => None,
            };
            let tp = ds.transcription_path(name);
            let truth = match tp.exists() {
                true => Some(read_transcription(&tp)?),
                false => None,
            };
            Ok((kin, feats, truth, split))
        })
        .py()?;
    let d = PyDict::new(py);
    d.set_item("split", split)?;
    match kin {
        Some(k) => {
            let n = k.len();
            let a = PyArray1::from_vec(py, k.rows).reshape([n, columns])?;
            d.set_item("kinematics", a)?;
        }
        None => d.set_item("kinematics", py.None())?,
    }
    let f = PyArray1::from_vec(py, feats.data).reshape([feats.t, feats.dim])?;
    d.set_item("features", f)?;
    d.set_item(
        "feature_frames",
        feats
            .frames
            .map(|fr| PyArray1::from_vec(py, fr.into_iter().map(|v| v as i64).collect())),
    )?;
    d.set_item(
        "truth",
        truth.map(|t| {
            t.into_iter()
                .map(|g| (g.start as i64, g.end as i64, g.gesture))
                .collect::<Vec<_>>()
        }),
    )?;
    Ok(d)
}

#[pymodule]
fn _mrgnet(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Engine>()?;
    m.add_class::<Model>()?;
    m.add_class::<Prediction>()?;
    m.add_class::<live::LiveStream>()?;
    m.add_class::<live::LiveStreams>()?;
    m.add_function(wrap_pyfunction!(metrics, m)?)?;
    m.add_function(wrap_pyfunction!(read_trial, m)?)?;
    Ok(())
}
