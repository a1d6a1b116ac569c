//! Live streams under Python: one 30 Hz frame a push, sampled at the model's rate as `mrgnet
//! stream --stdin` samples; a batch of them (`Session::streams`) pushed a frame each at once.

use std::sync::{Arc, Mutex};

use mrgnet::io::live::{frame_of, LiveFrame};
use mrgnet::model::stream::{Final, Sample, Stream, Streams};
use mrgnet::model::Session;
use mrgnet::report::live_sample;
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::OrPy;

fn finals<'py>(py: Python<'py>, s: &Session, f: &[Final]) -> PyResult<Bound<'py, PyList>> {
    let stride = s.meta.sample_stride();
    let out = PyList::empty(py);
    for fin in f {
        let d = PyDict::new(py);
        d.set_item("sample", fin.sample)?;
        d.set_item("frame", fin.sample * stride)?;
        d.set_item(
            "time_s",
            (fin.sample * stride) as f64 / s.meta.source_rate_hz,
        )?;
        d.set_item("label", fin.label)?;
        d.set_item("gesture", &s.meta.gestures[fin.label])?;
        d.set_item("probs", PyArray1::from_slice(py, &fin.probs))?;
        out.append(d)?;
    }
    Ok(out)
}

/// One frame's kinematics row (float64, the file's columns) and, for a video model, its
/// features (float32), as a `--stdin` line holds them, read by the same code; `at` names the
/// push in messages.
fn frame(
    s: &Session,
    at: &str,
    kinematics: Option<&PyReadonlyArray1<'_, f64>>,
    features: Option<&PyReadonlyArray1<'_, f32>>,
) -> PyResult<LiveFrame> {
    let meta = &s.meta;
    let v = meta.model.variant;
    let mut vals = match kinematics {
        Some(k) => k
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?
            .to_vec(),
        None if v.uses_kinematics() => {
            return Err(PyValueError::new_err(format!(
                "{at}: this model needs kinematics"
            )))
        }
        // A line's kinematic columns, which this model does not read.
        None => vec![0.0; meta.kin_columns],
    };
    match features {
        // A model without video takes none: given ones are not read.
        Some(_) if !v.uses_video() => {}
        Some(f) => vals.extend(
            f.as_slice()
                .map_err(|e| PyValueError::new_err(e.to_string()))?
                .iter()
                .map(|&x| x as f64),
        ),
        None if v.uses_video() => {
            return Err(PyValueError::new_err(format!(
                "{at}: this model needs a features row of {}",
                meta.model.feature_dim
            )))
        }
        None => {}
    }
    frame_of(&vals, || at.to_string(), meta).py()
}

/// A push into a finished stream (its input ended, or its outputs were not finite).
fn finished(at: &str) -> mrgnet::Error {
    mrgnet::Error::usage(format!(
        "{at}: the stream has finished; reset it to start again"
    ))
}

/// A live stream: one 30 Hz frame a push, sampled at the model's rate as `--stdin` samples.
#[pyclass(frozen, module = "mrgnet._mrgnet")]
pub struct LiveStream {
    session: Arc<Session>,
    /// The engine's stream and the frames pushed so far.
    state: Mutex<(Stream, usize)>,
}

impl LiveStream {
    pub fn new(py: Python<'_>, s: &Arc<Session>, delay: Option<f64>) -> PyResult<Self> {
        let st = py
            .detach(|| match delay {
                Some(d) => s.stream_with_delay(d),
                None => s.stream(),
            })
            .py()?;
        Ok(LiveStream {
            session: s.clone(),
            state: Mutex::new((st, 0)),
        })
    }
}

#[pymethods]
impl LiveStream {
    /// One frame's kinematics row and, for a video model, its features; the labels that
    /// became final, as dicts.
    #[pyo3(signature = (kinematics, features=None))]
    fn push<'py>(
        &self,
        py: Python<'py>,
        kinematics: Option<PyReadonlyArray1<'py, f64>>,
        features: Option<PyReadonlyArray1<'py, f32>>,
    ) -> PyResult<Bound<'py, PyList>> {
        let s = &self.session;
        let pushed = self.state.lock().unwrap().1;
        let f = frame(
            s,
            &format!("push {}", pushed + 1),
            kinematics.as_ref(),
            features.as_ref(),
        )?;
        let stride = s.meta.sample_stride();
        let fin = py
            .detach(|| {
                let mut state = self.state.lock().unwrap();
                let (st, frames) = &mut *state;
                // A finished stream takes no frame, due or not: its sampling stays as it was.
                if st.is_finished() {
                    return Err(finished(&format!("push {}", *frames + 1)));
                }
                let this = *frames;
                *frames += 1;
                match this % stride {
                    0 => st.push(s, &live_sample(&f)),
                    _ => Ok(Vec::new()),
                }
            })
            .py()?;
        finals(py, s, &fin)
    }

    /// The end of input: the labels a delayed model still holds.
    fn finish<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let s = &self.session;
        let fin = py.detach(|| self.state.lock().unwrap().0.finish(s)).py()?;
        finals(py, s, &fin)
    }

    /// Samples pushed so far (at the model's rate).
    #[getter]
    fn samples(&self) -> usize {
        self.state.lock().unwrap().0.samples()
    }
}

/// Live streams in one batch: a push takes one 30 Hz frame for each stream (or none, for a
/// stream that has none this time), and advances all in one tick.
#[pyclass(frozen, module = "mrgnet._mrgnet")]
pub struct LiveStreams {
    session: Arc<Session>,
    /// The engine's batch and each stream's frames pushed so far.
    state: Mutex<(Streams, Vec<usize>)>,
}

impl LiveStreams {
    pub fn new(py: Python<'_>, s: &Arc<Session>, n: usize, delay: Option<f64>) -> PyResult<Self> {
        let st = py
            .detach(|| match delay {
                Some(d) => s.streams_with_delay(n, d),
                None => s.streams(n),
            })
            .py()?;
        Ok(LiveStreams {
            session: s.clone(),
            state: Mutex::new((st, vec![0; n])),
        })
    }

    fn check(&self, i: usize) -> PyResult<()> {
        let n = self.state.lock().unwrap().1.len();
        match i < n {
            true => Ok(()),
            false => Err(PyIndexError::new_err(format!(
                "stream {i}: the batch has {n} streams"
            ))),
        }
    }
}

#[pymethods]
impl LiveStreams {
    /// A frame for each stream (`kinematics[i]`, and `features[i]` for a video model; None
    /// for a stream without one this time); for each stream, the labels that became final.
    #[pyo3(signature = (kinematics, features=None))]
    fn push<'py>(
        &self,
        py: Python<'py>,
        kinematics: Vec<Option<PyReadonlyArray1<'py, f64>>>,
        features: Option<Vec<Option<PyReadonlyArray1<'py, f32>>>>,
    ) -> PyResult<Bound<'py, PyList>> {
        let s = &self.session;
        let pushed = self.state.lock().unwrap().1.clone();
        let n = pushed.len();
        if kinematics.len() != n || features.as_ref().is_some_and(|f| f.len() != n) {
            return Err(PyValueError::new_err(format!(
                "a push takes a frame (or None) for each of the {n} streams, got {} kinematics \
                 rows{}",
                kinematics.len(),
                features
                    .as_ref()
                    .map_or(String::new(), |f| format!(" and {} features rows", f.len()))
            )));
        }
        let mut frames = Vec::new();
        for (i, k) in kinematics.iter().enumerate() {
            let f = features.as_ref().and_then(|f| f[i].as_ref());
            if k.is_none() && f.is_none() {
                continue;
            }
            let at = format!("stream {i}, push {}", pushed[i] + 1);
            frames.push((i, frame(s, &at, k.as_ref(), f)?));
        }
        let stride = s.meta.sample_stride();
        let ticked = py
            .detach(|| {
                let mut state = self.state.lock().unwrap();
                let (st, counts) = &mut *state;
                // A finished stream takes no frame, due or not: refused before any advances.
                for (i, _) in &frames {
                    if st.is_finished(*i)? {
                        return Err(finished(&format!("stream {i}, push {}", counts[*i] + 1)));
                    }
                }
                // Each stream takes every stride-th of its frames.
                let due: Vec<(usize, Sample)> = (frames.iter())
                    .filter(|(i, _)| counts[*i] % stride == 0)
                    .map(|(i, f)| (*i, live_sample(f)))
                    .collect();
                // Past the checks every stream advances, one whose outputs fail included.
                let out = st.push(s, &due)?;
                for (i, _) in &frames {
                    counts[*i] += 1;
                }
                Ok(out)
            })
            .py()?;
        let out = PyList::empty(py);
        let mut by_stream: Vec<Vec<Final>> = vec![Vec::new(); n];
        for (i, f) in ticked {
            // A stream whose outputs were not finite has ended; the error names it.
            by_stream[i] = f.py()?;
        }
        for f in &by_stream {
            out.append(finals(py, s, f)?)?;
        }
        Ok(out)
    }

    /// Stream `i`'s input has ended: the labels its delay filter still holds. Its pushes are
    /// refused until a reset; the others go on.
    fn finish<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyList>> {
        self.check(i)?;
        let s = &self.session;
        let fin = py
            .detach(|| self.state.lock().unwrap().0.finish(s, i))
            .py()?;
        finals(py, s, &fin)
    }

    /// Stream `i` starts again at its first frame (a new trial or robot in its place).
    fn reset(&self, i: usize) -> PyResult<()> {
        self.check(i)?;
        let mut state = self.state.lock().unwrap();
        state.0.reset(i).py()?;
        state.1[i] = 0;
        Ok(())
    }

    /// Samples each stream has had so far (at the model's rate).
    #[getter]
    fn samples(&self) -> PyResult<Vec<usize>> {
        let state = self.state.lock().unwrap();
        (0..state.1.len())
            .map(|i| state.0.samples(i).py())
            .collect()
    }

    fn __len__(&self) -> usize {
        self.state.lock().unwrap().1.len()
    }
}
