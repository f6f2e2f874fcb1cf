//! A sampling profiler of the whole process, for the device machine (it has no perf, gdb or nsys).
//!
//! `setitimer(ITIMER_PROF)` sends SIGPROF every `period` of the process's CPU time to the thread
//! that is running; the handler, while a scope is active, unwinds that thread's stack
//! (`backtrace::trace_unsynchronized`, DWARF call frame information, so it passes through the CUDA
//! driver's frames too) into a preallocated buffer: no allocation, no lock. At the end the stacks are
//! counted per thread and written as text: every module's load bias (the main binary's addresses are
//! symbolised afterwards, here, against the unstripped build with `benches/symbolize_profile.py`),
//! shared libraries' dynamic symbols resolved in-process (`dladdr`), and one line per distinct stack.
//!
//! Unwinding in a signal handler is not strictly async-signal-safe (libgcc's unwinder can take the
//! loader's lock); the bench only profiles its steady state, after every library is loaded.

use starvla_core::{Error, Result};
use std::path::Path;

use std::sync::atomic::{AtomicU8, Ordering};

/// The part of a run that is sampled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// From start to finish.
    All = 1,
    /// `predict_action` calls only (the `vla` command's latency runs).
    Predict = 2,
    /// The forward passes without a graph of the `vla` command's step split.
    Forward = 3,
}

impl Scope {
    pub fn parse(v: &str) -> Result<Self> {
        match v {
            "all" => Ok(Self::All),
            "predict" => Ok(Self::Predict),
            "forward" => Ok(Self::Forward),
            other => Err(Error::Unknown { kind: "profile scope", name: other.into(), known: "all, predict, forward".into() }),
        }
    }
}

/// The scope asked for (0: not profiling).
static WANTED: AtomicU8 = AtomicU8::new(0);

#[cfg(all(target_os = "linux", target_arch = "x86_64"))]
mod imp {
    use std::collections::HashMap;
    use std::ffi::{CStr, c_int, c_void};
    use std::fmt::Write as _;
    use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicUsize, Ordering};

    /// Frames kept per stack (the innermost ones).
    pub const DEPTH: usize = 64;
    /// One record: thread id, frame count, the frames.
    const RECORD: usize = DEPTH + 2;

    static BUFFER: AtomicPtr<usize> = AtomicPtr::new(std::ptr::null_mut());
    static CAPACITY: AtomicUsize = AtomicUsize::new(0);
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    static ACTIVE: AtomicBool = AtomicBool::new(false);
    static SIGNALS: AtomicUsize = AtomicUsize::new(0);

    extern "C" fn on_sigprof(_sig: c_int, _info: *mut libc::siginfo_t, ctx: *mut c_void) {
        SIGNALS.fetch_add(1, Ordering::Relaxed);
        if !ACTIVE.load(Ordering::Relaxed) {
            return;
        }
        let buffer = BUFFER.load(Ordering::Acquire);
        let i = NEXT.fetch_add(1, Ordering::Relaxed);
        if buffer.is_null() || i >= CAPACITY.load(Ordering::Relaxed) {
            return;
        }
        // SAFETY: slot `i` is this handler's alone (fetch_add above) and lies inside the buffer;
        // the kernel passes the interrupted thread's `ucontext_t` as the third argument.
        unsafe {
            // The unwinder starts in this handler: the stack is kept from the interrupted
            // instruction on (the signal frame's exact address), the handler's own frames dropped.
            let interrupted = (*(ctx as *const libc::ucontext_t)).uc_mcontext.gregs[libc::REG_RIP as usize] as usize;
            let record = buffer.add(i * RECORD);
            let mut n = 0usize;
            let mut skipped = 0usize;
            backtrace::trace_unsynchronized(|frame| {
                let ip = frame.ip() as usize;
                if n == 0 && ip != interrupted {
                    skipped += 1;
                    return skipped < 32;
                }
                *record.add(2 + n) = ip;
                n += 1;
                n < DEPTH
            });
            if n == 0 {
                // Not found (an unwinder that reports the signal frame otherwise): the whole stack.
                backtrace::trace_unsynchronized(|frame| {
                    *record.add(2 + n) = frame.ip() as usize;
                    n += 1;
                    n < DEPTH
                });
            }
            *record = libc::syscall(libc::SYS_gettid) as usize;
            *record.add(1) = n;
        }
    }

    pub fn start(capacity: usize, period_us: i64) -> Result<(), String> {
        if !BUFFER.load(Ordering::Acquire).is_null() {
            return Err("the profiler is already running".into());
        }
        let buffer = vec![0usize; capacity * RECORD].leak();
        CAPACITY.store(capacity, Ordering::Relaxed);
        BUFFER.store(buffer.as_mut_ptr(), Ordering::Release);
        // SAFETY: plain libc calls with initialised arguments; the handler only touches atomics and
        // its own slot of the leaked buffer.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_sigprof as *const () as usize;
            action.sa_flags = libc::SA_SIGINFO | libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            if libc::sigaction(libc::SIGPROF, &action, std::ptr::null_mut()) != 0 {
                return Err(format!("sigaction: {}", std::io::Error::last_os_error()));
            }
            let tick = libc::timeval { tv_sec: 0, tv_usec: period_us as libc::suseconds_t };
            let timer = libc::itimerval { it_interval: tick, it_value: tick };
            if libc::setitimer(libc::ITIMER_PROF, &timer, std::ptr::null_mut()) != 0 {
                return Err(format!("setitimer: {}", std::io::Error::last_os_error()));
            }
        }
        Ok(())
    }

    pub fn scope(on: bool) {
        ACTIVE.store(on, Ordering::Relaxed);
    }

    struct Module {
        name: String,
        bias: usize,
        ranges: Vec<(usize, usize)>,
    }

    fn modules() -> Vec<Module> {
        unsafe extern "C" fn each(info: *mut libc::dl_phdr_info, _size: usize, data: *mut c_void) -> c_int {
            // SAFETY: the loader passes a valid `dl_phdr_info`; `data` is the Vec below.
            unsafe {
                let out = &mut *(data as *mut Vec<Module>);
                let info = &*info;
                let name = if info.dlpi_name.is_null() { String::new() } else { CStr::from_ptr(info.dlpi_name).to_string_lossy().into_owned() };
                let bias = info.dlpi_addr as usize;
                let mut ranges = Vec::new();
                for k in 0..info.dlpi_phnum as usize {
                    let ph = &*info.dlpi_phdr.add(k);
                    if ph.p_type == libc::PT_LOAD && ph.p_flags & libc::PF_X != 0 {
                        ranges.push((bias + ph.p_vaddr as usize, bias + (ph.p_vaddr + ph.p_memsz) as usize));
                    }
                }
                out.push(Module { name, bias, ranges });
            }
            0
        }
        let mut out: Vec<Module> = Vec::new();
        // SAFETY: `each` only writes into `out`, which outlives the call.
        unsafe { libc::dl_iterate_phdr(Some(each), &mut out as *mut Vec<Module> as *mut c_void) };
        out
    }

    fn thread_names() -> HashMap<usize, String> {
        let mut names = HashMap::new();
        if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
            for e in dir.flatten() {
                if let Ok(tid) = e.file_name().to_string_lossy().parse::<usize>() {
                    let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
                    names.insert(tid, comm.trim().to_string());
                }
            }
        }
        names
    }

    /// Stops the timer and renders the profile (see the module's documentation for the format).
    pub fn stop() -> String {
        ACTIVE.store(false, Ordering::Relaxed);
        // SAFETY: a zero interval disarms the timer.
        unsafe {
            let zero = libc::itimerval { it_interval: libc::timeval { tv_sec: 0, tv_usec: 0 }, it_value: libc::timeval { tv_sec: 0, tv_usec: 0 } };
            libc::setitimer(libc::ITIMER_PROF, &zero, std::ptr::null_mut());
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
        let buffer = BUFFER.load(Ordering::Acquire);
        let taken = NEXT.load(Ordering::Relaxed);
        let capacity = CAPACITY.load(Ordering::Relaxed);
        let kept = taken.min(capacity);
        let mut stacks: HashMap<(usize, Vec<usize>), usize> = HashMap::new();
        for i in 0..kept {
            // SAFETY: records below `kept` were written by the handler, which no longer runs.
            let record = unsafe { std::slice::from_raw_parts(buffer.add(i * RECORD), RECORD) };
            let (tid, n) = (record[0], record[1].min(DEPTH));
            if tid == 0 {
                continue; // interrupted before it finished (cannot happen once the timer is off)
            }
            *stacks.entry((tid, record[2..2 + n].to_vec())).or_default() += 1;
        }
        let modules = modules();
        let names = thread_names();
        let mut out = String::new();
        let _ = writeln!(out, "# starvla-bench profile: {kept} stacks kept of {taken} taken, {} signals", SIGNALS.load(Ordering::Relaxed));
        for (k, m) in modules.iter().enumerate() {
            let ranges: Vec<String> = m.ranges.iter().map(|(a, b)| format!("{a:x}-{b:x}")).collect();
            let _ = writeln!(out, "module {k} {:x} {} {}", m.bias, ranges.join(","), if m.name.is_empty() { "<main>" } else { &m.name });
        }
        let mut tids: Vec<usize> = stacks.keys().map(|(t, _)| *t).collect();
        tids.sort();
        tids.dedup();
        for t in &tids {
            let _ = writeln!(out, "thread {t} {}", names.get(t).map(String::as_str).unwrap_or("(exited)"));
        }
        // Shared libraries' frames by their dynamic symbols (the main binary's are symbolised later).
        let mut resolved: HashMap<usize, String> = HashMap::new();
        for (_, ips) in stacks.keys() {
            for &ip in ips {
                if resolved.contains_key(&ip) {
                    continue;
                }
                let module = modules.iter().position(|m| m.ranges.iter().any(|&(a, b)| ip >= a && ip < b));
                let label = match module {
                    Some(k) if modules[k].name.is_empty() => format!("m{k}+{:x}", ip - modules[k].bias),
                    Some(k) => {
                        let mut info: libc::Dl_info = unsafe { std::mem::zeroed() };
                        // SAFETY: dladdr only reads the loader's tables.
                        let sym = if unsafe { libc::dladdr(ip as *const c_void, &mut info) } != 0 && !info.dli_sname.is_null() {
                            let name = unsafe { CStr::from_ptr(info.dli_sname) }.to_string_lossy().into_owned();
                            format!("{name}+{:x}", ip - info.dli_saddr as usize)
                        } else {
                            format!("+{:x}", ip - modules[k].bias)
                        };
                        let lib = modules[k].name.rsplit('/').next().unwrap_or("").to_string();
                        format!("[{lib}]{sym}")
                    }
                    None => format!("?{ip:x}"),
                };
                resolved.insert(ip, label);
            }
        }
        let mut lines: Vec<(&(usize, Vec<usize>), &usize)> = stacks.iter().collect();
        lines.sort_by(|a, b| b.1.cmp(a.1));
        for ((tid, ips), count) in lines {
            let frames: Vec<&str> = ips.iter().map(|ip| resolved[ip].as_str()).collect();
            let _ = writeln!(out, "stack {tid} {count} {}", frames.join(" "));
        }
        out
    }
}

/// Starts sampling `scope`: one sample per `period_us` of the process's CPU time, at most
/// `capacity` stacks.
pub fn start(scope: Scope, capacity: usize, period_us: i64) -> Result<()> {
    #[cfg(all(target_os = "linux", target_arch = "x86_64"))]
    {
        imp::start(capacity, period_us).map_err(|e| Error::Input(format!("profiler: {e}")))?;
        WANTED.store(scope as u8, Ordering::Relaxed);
        if scope == Scope::All {
            imp::scope(true);
        }
        Ok(())
    }
    #[cfg(not(all(target_os = "linux", target_arch = "x86_64")))]
    {
        let _ = (scope, capacity, period_us);
        Err(Error::Unsupported("--profile samples stacks on x86-64 Linux only".into()))
    }
}

/// Marks the start (`on`) or the end of a region of kind `region`: recorded if it is the scope.
pub fn region(region: Scope, on: bool) {
    if WANTED.load(Ordering::Relaxed) == region as u8 && region != Scope::All {
        #[cfg(all(target_os = "linux", target_arch = "x86_64"))]
        imp::scope(on);
        #[cfg(not(all(target_os = "linux", target_arch = "x86_64")))]
        let _ = on;
    }
}

/// Stops sampling and writes the profile to `path` (nothing if no profile was started).
pub fn finish(path: &Path) -> Result<()> {
    if WANTED.load(Ordering::Relaxed) == 0 {
        return Ok(());
    }
    #[cfg(all(target_os = "linux", target_arch = "x86_64"))]
    {
        let text = imp::stop();
        std::fs::write(path, text).map_err(|e| Error::io(path, e))
    }
    #[cfg(not(all(target_os = "linux", target_arch = "x86_64")))]
    {
        let _ = path;
        Ok(())
    }
}
