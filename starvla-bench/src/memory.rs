//! Peak GPU memory as `nvidia-smi` reports it for the card (what the PyTorch reference samples the
//! same way), every 50 ms while a section runs. Includes the allocator's reserve on both sides.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// A background sampler; `peak_mib` is the maximum since [`MemorySampler::reset`].
pub struct MemorySampler {
    stop: Arc<AtomicBool>,
    peak: Arc<AtomicU64>,
    /// cubecl's pools (with a probe): the largest in-use and reserved MiB seen since `reset`.
    pool_in_use: Arc<AtomicU64>,
    pool_reserved: Arc<AtomicU64>,
    has_probe: bool,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Used memory of GPU 0 in MiB, when `nvidia-smi` answers.
pub fn used_mib() -> Option<u64> {
    let out = std::process::Command::new("nvidia-smi").args(["--query-gpu=memory.used", "--format=csv,noheader,nounits", "--id=0"]).output().ok()?;
    String::from_utf8_lossy(&out.stdout).trim().parse().ok()
}

/// The card's name, when `nvidia-smi` answers.
pub fn gpu_name() -> Option<String> {
    let out = std::process::Command::new("nvidia-smi").args(["--query-gpu=name", "--format=csv,noheader", "--id=0"]).output().ok()?;
    let s = String::from_utf8_lossy(&out.stdout).trim().to_string();
    (!s.is_empty()).then_some(s)
}

impl MemorySampler {
    /// Starts sampling when there is a GPU to ask (`None` otherwise); with a `probe`, cubecl's
    /// pools too.
    pub fn start(probe: Option<PoolProbe>) -> Option<Self> {
        used_mib()?;
        let stop = Arc::new(AtomicBool::new(false));
        let peak = Arc::new(AtomicU64::new(0));
        let pool_in_use = Arc::new(AtomicU64::new(0));
        let pool_reserved = Arc::new(AtomicU64::new(0));
        let has_probe = probe.is_some();
        let (s, p, u, r) = (stop.clone(), peak.clone(), pool_in_use.clone(), pool_reserved.clone());
        let thread = std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                if let Some(mib) = used_mib() {
                    p.fetch_max(mib, Ordering::Relaxed);
                }
                if let Some((in_use, reserved)) = probe.as_ref().and_then(|f| f()) {
                    u.fetch_max(in_use, Ordering::Relaxed);
                    r.fetch_max(reserved, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        });
        Some(Self { stop, peak, pool_in_use, pool_reserved, has_probe, thread: Some(thread) })
    }

    pub fn reset(&self) {
        self.peak.store(used_mib().unwrap_or(0), Ordering::Relaxed);
        self.pool_in_use.store(0, Ordering::Relaxed);
        self.pool_reserved.store(0, Ordering::Relaxed);
    }

    pub fn peak_mib(&self) -> u64 {
        self.peak.load(Ordering::Relaxed)
    }

    /// The largest (in use, reserved) MiB of cubecl's pools seen since `reset`, with a probe.
    pub fn pool_peaks_mib(&self) -> Option<(u64, u64)> {
        self.has_probe.then(|| (self.pool_in_use.load(Ordering::Relaxed), self.pool_reserved.load(Ordering::Relaxed)))
    }
}

impl Drop for MemorySampler {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Reads cubecl's memory pools of one stream, in MiB: (in use, reserved).
pub type PoolProbe = Box<dyn Fn() -> Option<(u64, u64)> + Send>;

/// A probe of cubecl's pools on the calling thread's stream (memory is managed per stream), to
/// be called from another thread; `None` off CUDA. Pages are never given back during a run, so
/// `reserved` is also its peak; what `nvidia-smi` shows above it is the CUDA context, cuBLASLt's
/// workspace and the parameters' persistent memory.
pub fn pool_probe<B: burn::tensor::backend::Backend>(device: &B::Device) -> Option<PoolProbe> {
    #[cfg(feature = "cuda")]
    {
        use burn_cubecl::cubecl::Runtime;
        let any: &dyn std::any::Any = device;
        let device = any.downcast_ref::<burn_cubecl::cubecl::cuda::CudaDevice>()?;
        let mut client = burn_cubecl::cubecl::cuda::CudaRuntime::client(device);
        // SAFETY: the client only reads the usage of the stream this thread works on.
        unsafe { client.set_stream(burn_cubecl::cubecl::stream_id::StreamId::current()) };
        Some(Box::new(move || client.memory_usage().ok().map(|u| (u.bytes_in_use >> 20, u.bytes_reserved >> 20))))
    }
    #[cfg(not(feature = "cuda"))]
    {
        let _ = device;
        None
    }
}
