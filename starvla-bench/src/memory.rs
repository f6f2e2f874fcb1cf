//! Peak GPU memory as `nvidia-smi` reports it for the card (what the PyTorch reference samples the
//! same way), every 50 ms while a section runs. Includes the allocator's reserve on both sides.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// A background sampler; `peak_mib` is the maximum since [`MemorySampler::reset`].
pub struct MemorySampler {
    stop: Arc<AtomicBool>,
    peak: Arc<AtomicU64>,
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
    /// Starts sampling when there is a GPU to ask (`None` otherwise).
    pub fn start() -> Option<Self> {
        used_mib()?;
        let stop = Arc::new(AtomicBool::new(false));
        let peak = Arc::new(AtomicU64::new(0));
        let (s, p) = (stop.clone(), peak.clone());
        let thread = std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                if let Some(mib) = used_mib() {
                    p.fetch_max(mib, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        });
        Some(Self { stop, peak, thread: Some(thread) })
    }

    pub fn reset(&self) {
        self.peak.store(used_mib().unwrap_or(0), Ordering::Relaxed);
    }

    pub fn peak_mib(&self) -> u64 {
        self.peak.load(Ordering::Relaxed)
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
