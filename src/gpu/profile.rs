//! Time per kernel: while a context profiles, a recorder submits each dispatch alone and waits
//! for it, so that the wall time of every dispatch is known (native only). This serialises the
//! work and costs a submit per dispatch, so profiled runs are for finding where the time goes,
//! not for the headline timings. On a software adapter the device is the CPU, so a dispatch's
//! wall time is its cost; on a GPU it includes the submit's overhead.

use std::collections::BTreeMap;
use std::sync::Mutex;

/// Time spent in one kernel (`shader::entry`) over a profiled run.
#[derive(Debug, Clone, PartialEq)]
pub struct KernelTime {
    pub kernel: String,
    pub dispatches: u64,
    pub ms: f64,
    /// Necessary FLOPs of its dispatches (the counters' measure).
    pub flops: u64,
}

impl KernelTime {
    pub fn gflops(&self) -> f64 {
        self.flops as f64 / (self.ms.max(1e-9) * 1e6)
    }
}

/// The kernels' times while profiling is on; `None` while off.
#[derive(Default)]
pub(crate) struct Profile(Mutex<Option<BTreeMap<String, KernelTime>>>);

// Profiled runs are native only (a browser's submits do not wait).
#[cfg_attr(target_arch = "wasm32", allow(dead_code))]
impl Profile {
    pub(crate) fn on(&self) -> bool {
        self.0.lock().unwrap().is_some()
    }

    pub(crate) fn add(&self, kernel: &str, ms: f64, flops: u64) {
        if let Some(map) = self.0.lock().unwrap().as_mut() {
            let e = map.entry(kernel.to_string()).or_insert_with(|| KernelTime {
                kernel: kernel.to_string(),
                dispatches: 0,
                ms: 0.0,
                flops: 0,
            });
            e.dispatches += 1;
            e.ms += ms;
            e.flops += flops;
        }
    }
}

impl crate::gpu::Context {
    /// Start timing every dispatch alone (forgetting what an earlier profile gathered).
    pub fn start_profile(&self) {
        *self.profile.0.lock().unwrap() = Some(BTreeMap::new());
    }

    /// Stop profiling; the kernels' times, the slowest first.
    pub fn take_profile(&self) -> Vec<KernelTime> {
        let map = self.profile.0.lock().unwrap().take().unwrap_or_default();
        let mut v: Vec<KernelTime> = map.into_values().collect();
        v.sort_by(|a, b| b.ms.total_cmp(&a.ms));
        v
    }

    /// `f` run with every dispatch timed alone: its value and the kernels' times, the slowest
    /// first. Profiling is off again after it, whether or not `f` failed.
    pub fn profiled<T, E>(
        &self,
        f: impl FnOnce() -> std::result::Result<T, E>,
    ) -> std::result::Result<(T, Vec<KernelTime>), E> {
        self.start_profile();
        let done = f();
        let kernels = self.take_profile();
        done.map(|v| (v, kernels))
    }
}
