//! Real-time setup of the calling thread, every step reported.
//!
//! Why each step:
//! - `mlockall(MCL_CURRENT | MCL_FUTURE)`: a page fault on the control path costs tens of
//!   microseconds to milliseconds (more if the page was swapped out); locking faults everything
//!   in now and keeps it resident.
//! - stack pre-fault: the control thread's stack pages are touched once at setup, so its deepest
//!   call chain does not fault later (with `MCL_FUTURE` the touched pages stay locked).
//! - CPU pinning: migration between cores costs cache warmth and can queue the thread behind
//!   another core's work; an isolated core is the intended target.
//! - SCHED_FIFO: the control thread preempts every normal thread the moment its wake-up arrives.
//! - `/dev/cpu_dma_latency` = 0: keeps idle CPUs out of deep C-states, which halves the event
//!   wake-up latency on this class of machine (see `shared/iceoryx2-notes.md`). The request lasts
//!   while the file stays open and is process-wide, so the [`DmaLatencyHold`] must live on the
//!   main thread (or in the [`RtReport`] kept there) for the daemon's whole run.
//!
//! Setup is loud: every step yields a [`StepOutcome`], and failures name the exact cause and the
//! knob that fixes it. With [`RtSettings::required`] a failure is fatal ([`RtSetupError`]).

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::{self, Write};

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// Status bit: `mlockall` succeeded.
pub const MLOCK_OK: u32 = 1;
/// Status bit: the thread is pinned to the configured CPU.
pub const AFFINITY_OK: u32 = 2;
/// Status bit: the thread runs under SCHED_FIFO at the configured priority.
pub const SCHED_FIFO_OK: u32 = 4;
/// Status bit: `/dev/cpu_dma_latency` is held at 0 µs.
pub const DMA_LATENCY_OK: u32 = 8;
/// Status bit: the thread's stack was pre-faulted.
pub const STACK_PREFAULTED: u32 = 16;

/// Default amount of stack pre-faulted by the control thread, bytes. Deeper than any control
/// path we expect (the controllers keep their state in fixed-size structs, not on the stack),
/// and well inside std's 2 MiB default thread stack.
pub const DEFAULT_STACK_PREFAULT_BYTES: usize = 256 * 1024;

/// Stack kept free beyond the pre-fault request, bytes: the frames of the pre-fault itself and
/// of whatever called it must still fit.
const STACK_MARGIN_BYTES: usize = 64 * 1024;
const PAGE_BYTES: usize = 4096;
/// Size of one stack frame of the pre-fault recursion, bytes.
const STACK_CHUNK_BYTES: usize = 16 * 1024;
const DMA_LATENCY_PATH: &str = "/dev/cpu_dma_latency";

/// What to do to the calling thread (and, for memory locking and the DMA latency hold, to the
/// process).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtSettings {
    /// CPU to pin the thread to; `None` leaves the affinity alone.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority, 1..=99 (99 is the highest; leave room above for kernel threads that
    /// must preempt the control loop, e.g. the timer softirq thread).
    pub priority: u8,
    /// Call `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub lock_memory: bool,
    /// Open `/dev/cpu_dma_latency` and hold it at 0 µs.
    pub hold_dma_latency: bool,
    /// Treat any failed step as fatal.
    pub required: bool,
    /// Bytes of the thread's stack to touch now; 0 skips the step.
    pub stack_prefault_bytes: usize,
}

impl Default for RtSettings {
    fn default() -> Self {
        RtSettings {
            cpu: None,
            priority: 80,
            lock_memory: true,
            hold_dma_latency: false,
            required: false,
            stack_prefault_bytes: DEFAULT_STACK_PREFAULT_BYTES,
        }
    }
}

/// Why one step failed: the errno and a sentence naming the cause and the fix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtStepError {
    /// The `errno` the kernel returned (or the one that describes our own check, e.g. `EINVAL`
    /// for a CPU outside the allowed set).
    pub errno: i32,
    /// The cause and what to change, in words.
    pub explanation: String,
}

impl fmt::Display for RtStepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.explanation, errno_name(self.errno))
    }
}

impl std::error::Error for RtStepError {}

/// The outcome of one setup step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StepOutcome {
    /// The step was done.
    Ok,
    /// The step is not configured.
    Skipped,
    /// The step was configured and failed.
    Failed {
        /// The `errno` behind the failure.
        errno: i32,
        /// The cause and what to change.
        explanation: String,
    },
}

impl StepOutcome {
    fn from_result<T>(result: Result<T, RtStepError>) -> (StepOutcome, Option<T>) {
        match result {
            Ok(value) => (StepOutcome::Ok, Some(value)),
            Err(e) => (
                StepOutcome::Failed {
                    errno: e.errno,
                    explanation: e.explanation,
                },
                None,
            ),
        }
    }

    /// Whether the step was done.
    pub fn is_ok(&self) -> bool {
        matches!(self, StepOutcome::Ok)
    }

    /// Whether the step was configured and failed.
    pub fn is_failed(&self) -> bool {
        matches!(self, StepOutcome::Failed { .. })
    }
}

/// The setup steps, in the order [`setup_realtime`] runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtStep {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    LockMemory,
    /// Touch the stack.
    PrefaultStack,
    /// Pin to one CPU.
    Affinity,
    /// SCHED_FIFO at the priority.
    SchedFifo,
    /// Hold `/dev/cpu_dma_latency` at 0.
    DmaLatency,
}

impl RtStep {
    /// All steps, in execution order. Memory is locked first so that everything touched
    /// afterwards (the stack among it) stays resident.
    pub const ALL: [RtStep; 5] = [
        RtStep::LockMemory,
        RtStep::PrefaultStack,
        RtStep::Affinity,
        RtStep::SchedFifo,
        RtStep::DmaLatency,
    ];

    /// The status bit set when this step succeeded.
    pub fn status_bit(self) -> u32 {
        match self {
            RtStep::LockMemory => MLOCK_OK,
            RtStep::PrefaultStack => STACK_PREFAULTED,
            RtStep::Affinity => AFFINITY_OK,
            RtStep::SchedFifo => SCHED_FIFO_OK,
            RtStep::DmaLatency => DMA_LATENCY_OK,
        }
    }
}

/// An open `/dev/cpu_dma_latency` holding the CPU wake-up latency request at 0 µs. The request
/// ends when this is dropped, so keep it alive for as long as the control loop runs.
#[derive(Debug)]
pub struct DmaLatencyHold {
    _file: File,
}

impl DmaLatencyHold {
    /// Opens `/dev/cpu_dma_latency` and writes a 0 µs request.
    pub fn open() -> Result<DmaLatencyHold, RtStepError> {
        let mut file = OpenOptions::new()
            .write(true)
            .open(DMA_LATENCY_PATH)
            .map_err(|e| {
                let errno = e.raw_os_error().unwrap_or(0);
                let explanation = match errno {
                    libc::ENOENT => format!(
                        "{DMA_LATENCY_PATH} does not exist: the kernel has no PM QoS device \
                         (CONFIG_CPU_IDLE off) or the container does not expose it; bind-mount \
                         it or set rt.hold_dma_latency = false"
                    ),
                    libc::EACCES | libc::EPERM => format!(
                        "opening {DMA_LATENCY_PATH} for writing is not permitted: run as root or \
                         grant the daemon's user write access (udev rule)"
                    ),
                    _ => format!("cannot open {DMA_LATENCY_PATH} for writing: {e}"),
                };
                RtStepError { errno, explanation }
            })?;
        // The device takes a binary native-endian i32 in microseconds.
        file.write_all(&0i32.to_ne_bytes())
            .map_err(|e| RtStepError {
                errno: e.raw_os_error().unwrap_or(0),
                explanation: format!("writing 0 to {DMA_LATENCY_PATH} failed: {e}"),
            })?;
        Ok(DmaLatencyHold { _file: file })
    }
}

/// One outcome per step, the settings they answer, and the DMA latency hold if one was taken.
#[derive(Debug)]
pub struct RtReport {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub lock_memory: StepOutcome,
    /// Stack pre-fault.
    pub stack_prefault: StepOutcome,
    /// CPU pinning.
    pub affinity: StepOutcome,
    /// SCHED_FIFO.
    pub sched_fifo: StepOutcome,
    /// `/dev/cpu_dma_latency`.
    pub dma_latency: StepOutcome,
    settings: RtSettings,
    dma_hold: Option<DmaLatencyHold>,
}

impl RtReport {
    /// The outcome of one step.
    pub fn outcome(&self, step: RtStep) -> &StepOutcome {
        match step {
            RtStep::LockMemory => &self.lock_memory,
            RtStep::PrefaultStack => &self.stack_prefault,
            RtStep::Affinity => &self.affinity,
            RtStep::SchedFifo => &self.sched_fifo,
            RtStep::DmaLatency => &self.dma_latency,
        }
    }

    /// The settings the report answers.
    pub fn settings(&self) -> &RtSettings {
        &self.settings
    }

    /// Takes the DMA latency hold out of the report (to keep it somewhere else; dropping it
    /// ends the request).
    pub fn take_dma_hold(&mut self) -> Option<DmaLatencyHold> {
        self.dma_hold.take()
    }

    /// Whether a DMA latency hold is still owned by the report.
    pub fn holds_dma_latency(&self) -> bool {
        self.dma_hold.is_some()
    }

    /// [`MLOCK_OK`] | [`AFFINITY_OK`] | ... for the steps that succeeded; the telemetry carries
    /// this word.
    pub fn status_bits(&self) -> u32 {
        RtStep::ALL
            .iter()
            .filter(|&&step| self.outcome(step).is_ok())
            .map(|&step| step.status_bit())
            .fold(0, |bits, bit| bits | bit)
    }

    /// Every step was configured and succeeded.
    pub fn all_ok(&self) -> bool {
        RtStep::ALL.iter().all(|&step| self.outcome(step).is_ok())
    }

    /// Some configured step failed: the loop runs, but with weaker timing guarantees.
    pub fn is_degraded(&self) -> bool {
        RtStep::ALL
            .iter()
            .any(|&step| self.outcome(step).is_failed())
    }

    /// One line per step, e.g. `rt: mlockall(MCL_CURRENT|MCL_FUTURE) ... ok`.
    pub fn lines(&self) -> Vec<String> {
        RtStep::ALL
            .iter()
            .map(|&step| {
                let outcome = match self.outcome(step) {
                    StepOutcome::Ok => "ok".to_string(),
                    StepOutcome::Skipped => "skipped (not configured)".to_string(),
                    StepOutcome::Failed { errno, explanation } => {
                        format!("FAILED: {explanation} ({})", errno_name(*errno))
                    }
                };
                format!("rt: {} ... {outcome}", self.step_label(step))
            })
            .collect()
    }

    /// Prints [`RtReport::lines`] to stderr. Setup is loud on purpose: a daemon that silently
    /// runs without SCHED_FIFO looks healthy until its latencies are read.
    pub fn print_to_stderr(&self) {
        for line in self.lines() {
            eprintln!("{line}");
        }
    }

    fn step_label(&self, step: RtStep) -> String {
        let s = &self.settings;
        match step {
            RtStep::LockMemory => "mlockall(MCL_CURRENT|MCL_FUTURE)".to_string(),
            RtStep::PrefaultStack => format!("stack prefault {} bytes", s.stack_prefault_bytes),
            RtStep::Affinity => match s.cpu {
                Some(cpu) => format!("pin to CPU {cpu}"),
                None => "pin to CPU".to_string(),
            },
            RtStep::SchedFifo => format!("SCHED_FIFO {}", s.priority),
            RtStep::DmaLatency => format!("{DMA_LATENCY_PATH} = 0 us"),
        }
    }
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for line in self.lines() {
            writeln!(f, "{line}")?;
        }
        Ok(())
    }
}

/// A step failed while [`RtSettings::required`] was set. Carries the whole report so the caller
/// can print it before exiting.
#[derive(Debug)]
pub struct RtSetupError {
    /// The report with at least one failed step (boxed: it is large and errors travel far).
    pub report: Box<RtReport>,
}

impl fmt::Display for RtSetupError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "real-time setup failed and rt.required is set:")?;
        for step in RtStep::ALL {
            if let StepOutcome::Failed { errno, explanation } = self.report.outcome(step) {
                write!(
                    f,
                    " [{}: {explanation} ({})]",
                    self.report.step_label(step),
                    errno_name(*errno)
                )?;
            }
        }
        Ok(())
    }
}

impl std::error::Error for RtSetupError {}

/// Runs every configured step on the calling thread and reports each.
///
/// Call it on the control thread itself (affinity, priority and the stack are per thread);
/// `mlockall` and the DMA latency hold are process-wide, so the returned report (which owns the
/// hold) should be sent back to the main thread and kept there. With `required`, any failure is
/// returned as [`RtSetupError`]; otherwise failures only degrade the report.
pub fn setup_realtime(settings: &RtSettings) -> Result<RtReport, RtSetupError> {
    let lock_memory_outcome = if settings.lock_memory {
        StepOutcome::from_result(lock_memory()).0
    } else {
        StepOutcome::Skipped
    };
    let stack_prefault = if settings.stack_prefault_bytes > 0 {
        StepOutcome::from_result(prefault_stack(settings.stack_prefault_bytes)).0
    } else {
        StepOutcome::Skipped
    };
    let affinity = match settings.cpu {
        Some(cpu) => StepOutcome::from_result(pin_current_thread(cpu)).0,
        None => StepOutcome::Skipped,
    };
    let sched_fifo = StepOutcome::from_result(set_current_thread_fifo(settings.priority)).0;
    let (dma_latency, dma_hold) = if settings.hold_dma_latency {
        StepOutcome::from_result(DmaLatencyHold::open())
    } else {
        (StepOutcome::Skipped, None)
    };
    let report = RtReport {
        lock_memory: lock_memory_outcome,
        stack_prefault,
        affinity,
        sched_fifo,
        dma_latency,
        settings: settings.clone(),
        dma_hold,
    };
    if settings.required && report.is_degraded() {
        Err(RtSetupError {
            report: Box::new(report),
        })
    } else {
        Ok(report)
    }
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)` for the whole process.
pub fn lock_memory() -> Result<(), RtStepError> {
    // SAFETY: mlockall takes flags only and has no memory-safety preconditions.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        return Ok(());
    }
    let errno = last_errno();
    let memlock = rlimit_text(libc::RLIMIT_MEMLOCK);
    let explanation = match errno {
        libc::ENOMEM => format!(
            "ENOMEM: RLIMIT_MEMLOCK is {memlock} bytes, less than the process maps; set \
             LimitMEMLOCK=infinity in the unit or run as root"
        ),
        libc::EPERM => format!(
            "EPERM: no CAP_IPC_LOCK and RLIMIT_MEMLOCK is {memlock}; set LimitMEMLOCK=infinity \
             in the unit or run as root"
        ),
        libc::EAGAIN => "EAGAIN: some memory could not be locked (the kernel ran short of \
                         lockable pages)"
            .to_string(),
        _ => format!("mlockall failed: {}", io::Error::from_raw_os_error(errno)),
    };
    Err(RtStepError { errno, explanation })
}

/// Touches `bytes` of the calling thread's stack below the current frame, after checking that
/// they exist.
pub fn prefault_stack(bytes: usize) -> Result<(), RtStepError> {
    if let Some(available) = stack_bytes_below_here() {
        if bytes.saturating_add(STACK_MARGIN_BYTES) > available {
            return Err(RtStepError {
                errno: libc::EINVAL,
                explanation: format!(
                    "stack_prefault_bytes = {bytes} but only {available} bytes of this thread's \
                     stack are left (keeping {STACK_MARGIN_BYTES} spare); spawn the thread with \
                     a larger stack (std::thread::Builder::stack_size) or prefault less"
                ),
            });
        }
    }
    std::hint::black_box(touch_stack(bytes));
    Ok(())
}

/// Recursion with one fixed-size buffer per frame: Rust has no `alloca`, and a fixed buffer per
/// frame walks the stack down by `bytes` without unsafe code.
#[inline(never)]
fn touch_stack(remaining: usize) -> u8 {
    let mut chunk = [0u8; STACK_CHUNK_BYTES];
    for i in (0..STACK_CHUNK_BYTES).step_by(PAGE_BYTES) {
        chunk[i] = 1;
    }
    // black_box keeps the writes, and reading `chunk` after the recursive call keeps this frame
    // alive across it (no tail call reuses it).
    let chunk = std::hint::black_box(&mut chunk);
    let deeper = if remaining > STACK_CHUNK_BYTES {
        touch_stack(remaining - STACK_CHUNK_BYTES)
    } else {
        0
    };
    chunk[0].wrapping_add(deeper)
}

/// Bytes between the lowest address of the calling thread's stack and the current frame.
fn stack_bytes_below_here() -> Option<usize> {
    let here = 0u8;
    let here = std::hint::black_box(&here) as *const u8 as usize;
    // SAFETY: `attr` is initialised by pthread_getattr_np before it is read and destroyed once;
    // the out-pointers point to live locals.
    unsafe {
        let mut attr: libc::pthread_attr_t = std::mem::zeroed();
        if libc::pthread_getattr_np(libc::pthread_self(), &mut attr) != 0 {
            return None;
        }
        let mut low: *mut libc::c_void = std::ptr::null_mut();
        let mut size: libc::size_t = 0;
        let rc = libc::pthread_attr_getstack(&attr, &mut low, &mut size);
        libc::pthread_attr_destroy(&mut attr);
        if rc != 0 {
            return None;
        }
        here.checked_sub(low as usize)
    }
}

/// The CPUs the calling thread may run on.
pub fn allowed_cpus() -> Option<Vec<usize>> {
    core_affinity::get_core_ids().map(|ids| ids.into_iter().map(|c| c.id).collect())
}

/// Pins the calling thread to `cpu`, which must be in its allowed set.
pub fn pin_current_thread(cpu: usize) -> Result<(), RtStepError> {
    if let Some(allowed) = allowed_cpus() {
        if !allowed.contains(&cpu) {
            return Err(RtStepError {
                errno: libc::EINVAL,
                explanation: format!(
                    "CPU {cpu} is not in this thread's allowed set {} (cpuset or parent \
                     affinity); choose one of them for rt.cpu",
                    format_cpu_list(&allowed)
                ),
            });
        }
    }
    if core_affinity::set_for_current(core_affinity::CoreId { id: cpu }) {
        return Ok(());
    }
    let errno = last_errno();
    Err(RtStepError {
        errno,
        explanation: format!(
            "sched_setaffinity(CPU {cpu}) failed: {}",
            io::Error::from_raw_os_error(errno)
        ),
    })
}

/// Puts the calling thread under SCHED_FIFO at `priority` (1..=99).
pub fn set_current_thread_fifo(priority: u8) -> Result<(), RtStepError> {
    let out_of_range = || RtStepError {
        errno: libc::EINVAL,
        explanation: format!("priority {priority} is outside SCHED_FIFO's 1..=99"),
    };
    if !(1..=99).contains(&priority) {
        return Err(out_of_range());
    }
    let value = ThreadPriorityValue::try_from(priority).map_err(|_| out_of_range())?;
    let result = thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    );
    let errno = match result {
        Ok(()) => return Ok(()),
        Err(thread_priority::Error::OS(errno)) => errno,
        Err(thread_priority::Error::PriorityNotInRange(range)) => {
            return Err(RtStepError {
                errno: libc::EINVAL,
                explanation: format!(
                    "priority {priority} is outside this kernel's SCHED_FIFO range {range:?}"
                ),
            })
        }
        Err(other) => {
            return Err(RtStepError {
                errno: libc::EINVAL,
                explanation: format!("setting SCHED_FIFO {priority} failed: {other}"),
            })
        }
    };
    let explanation = match errno {
        libc::EPERM => {
            let limit = rlimit(libc::RLIMIT_RTPRIO);
            match limit {
                Some(n) if n != libc::RLIM_INFINITY && n < libc::rlim_t::from(priority) => {
                    format!(
                        "EPERM: RLIMIT_RTPRIO is {n} < priority {priority}; raise LimitRTPRIO= \
                         in the unit or run as root"
                    )
                }
                _ => format!(
                    "EPERM: RLIMIT_RTPRIO is {} (enough for {priority}) but the kernel refused: \
                     the process lacks CAP_SYS_NICE in its namespace (container?) or its cgroup \
                     has no real-time budget (cpu.rt_runtime_us = 0)",
                    rlimit_text(libc::RLIMIT_RTPRIO)
                ),
            }
        }
        _ => format!(
            "pthread_setschedparam(SCHED_FIFO, {priority}) failed: {}",
            io::Error::from_raw_os_error(errno)
        ),
    };
    Err(RtStepError { errno, explanation })
}

/// Explains the kernel's RT throttling if it is on, for the spin wait strategy.
///
/// A SCHED_FIFO thread that never sleeps uses its whole RT budget: the kernel then stops it for
/// `period - runtime` µs every period (50 ms each second with the defaults 950000/1000000), a
/// stall no benchmark shorter than a second shows. `None` when throttling is off
/// (`sched_rt_runtime_us = -1`) or the files cannot be read (not Linux).
pub fn rt_throttling_note() -> Option<String> {
    let read =
        |path: &str| -> Option<i64> { std::fs::read_to_string(path).ok()?.trim().parse().ok() };
    let runtime_us = read("/proc/sys/kernel/sched_rt_runtime_us")?;
    let period_us = read("/proc/sys/kernel/sched_rt_period_us")?;
    throttling_note(runtime_us, period_us)
}

/// [`rt_throttling_note`] for given values of `sched_rt_runtime_us` and `sched_rt_period_us`.
pub fn throttling_note(runtime_us: i64, period_us: i64) -> Option<String> {
    if runtime_us < 0 || period_us <= 0 || runtime_us >= period_us {
        return None;
    }
    let lost_us = period_us - runtime_us;
    let lost_ms_per_s = lost_us as f64 / period_us as f64 * 1000.0;
    Some(format!(
        "rt: RT throttling is on (sched_rt_runtime_us = {runtime_us} of sched_rt_period_us = \
         {period_us}): with wait = \"spin\" the SCHED_FIFO thread is stopped for {lost_us} us \
         every {period_us} us (~{lost_ms_per_s:.0} ms/s); set sysctl kernel.sched_rt_runtime_us=-1 \
         on a machine with an isolated core, or use wait = \"event\""
    ))
}

/// Human description of a [`RtReport::status_bits`] word, e.g. for the statistics report.
pub fn describe_status_bits(bits: u32) -> String {
    let flag = |bit: u32| if bits & bit != 0 { "yes" } else { "no" };
    format!(
        "rt: mlock {}, stack prefaulted {}, affinity {}, SCHED_FIFO {}, dma latency {}",
        flag(MLOCK_OK),
        flag(STACK_PREFAULTED),
        flag(AFFINITY_OK),
        flag(SCHED_FIFO_OK),
        flag(DMA_LATENCY_OK)
    )
}

/// `0-3,6,8-9` style list, as `taskset` and cpusets print it.
pub fn format_cpu_list(cpus: &[usize]) -> String {
    let mut sorted = cpus.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let start = sorted[i];
        let mut end = start;
        while i + 1 < sorted.len() && sorted[i + 1] == end + 1 {
            i += 1;
            end = sorted[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    if parts.is_empty() {
        "(empty)".to_string()
    } else {
        parts.join(",")
    }
}

fn last_errno() -> i32 {
    io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

/// `getrlimit`'s resource type differs between glibc (an unsigned enum) and musl (`c_int`).
#[cfg(target_env = "gnu")]
type RlimitResource = libc::__rlimit_resource_t;
#[cfg(not(target_env = "gnu"))]
type RlimitResource = libc::c_int;

fn rlimit(resource: RlimitResource) -> Option<libc::rlim_t> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `limit` is a live, writable rlimit struct.
    let rc = unsafe { libc::getrlimit(resource, &mut limit) };
    (rc == 0).then_some(limit.rlim_cur)
}

fn rlimit_text(resource: RlimitResource) -> String {
    match rlimit(resource) {
        Some(libc::RLIM_INFINITY) => "unlimited".to_string(),
        Some(n) => n.to_string(),
        None => "unknown".to_string(),
    }
}

fn errno_name(errno: i32) -> String {
    let name = match errno {
        libc::EPERM => "EPERM",
        libc::ENOENT => "ENOENT",
        libc::ENOMEM => "ENOMEM",
        libc::EACCES => "EACCES",
        libc::EAGAIN => "EAGAIN",
        libc::EINVAL => "EINVAL",
        libc::ESRCH => "ESRCH",
        _ => return format!("errno {errno}"),
    };
    format!("{name}, errno {errno}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_consistent(settings: &RtSettings, report: &RtReport) {
        let configured = [
            (RtStep::LockMemory, settings.lock_memory),
            (RtStep::PrefaultStack, settings.stack_prefault_bytes > 0),
            (RtStep::Affinity, settings.cpu.is_some()),
            (RtStep::SchedFifo, true),
            (RtStep::DmaLatency, settings.hold_dma_latency),
        ];
        let mut expected_bits = 0;
        for (step, is_configured) in configured {
            match report.outcome(step) {
                StepOutcome::Skipped => assert!(!is_configured, "{step:?} configured but skipped"),
                StepOutcome::Ok => {
                    assert!(is_configured, "{step:?} not configured but ok");
                    expected_bits |= step.status_bit();
                }
                StepOutcome::Failed { explanation, .. } => {
                    assert!(is_configured, "{step:?} not configured but failed");
                    assert!(
                        !explanation.is_empty(),
                        "{step:?} failed without explanation"
                    );
                }
            }
        }
        assert_eq!(report.status_bits(), expected_bits);
        assert_eq!(report.lines().len(), 5);
        assert_eq!(
            report.is_degraded(),
            RtStep::ALL.iter().any(|&s| report.outcome(s).is_failed())
        );
        assert_eq!(
            report.holds_dma_latency(),
            report.dma_latency.is_ok(),
            "the hold exists exactly when the step succeeded"
        );
    }

    #[test]
    fn setup_on_a_spawned_thread_reports_every_step_consistently() {
        let settings = RtSettings {
            cpu: Some(0),
            priority: 10,
            lock_memory: true,
            hold_dma_latency: true,
            required: false,
            stack_prefault_bytes: 128 * 1024,
        };
        let s = settings.clone();
        let report = std::thread::spawn(move || setup_realtime(&s))
            .join()
            .unwrap()
            .expect("required = false never returns an error");
        assert_consistent(&settings, &report);
        for line in report.lines() {
            assert!(line.starts_with("rt: "), "{line}");
        }
        // The prefault request fits a 2 MiB std thread stack, so nothing may refuse it.
        assert!(report.stack_prefault.is_ok());
        // Undo the process-wide lock so the rest of the test binary is not slowed by
        // MCL_FUTURE populating every new mapping.
        // SAFETY: munlockall has no preconditions.
        unsafe { libc::munlockall() };
    }

    #[test]
    fn unconfigured_steps_are_skipped() {
        let settings = RtSettings {
            cpu: None,
            priority: 1,
            lock_memory: false,
            hold_dma_latency: false,
            required: false,
            stack_prefault_bytes: 0,
        };
        let s = settings.clone();
        let report = std::thread::spawn(move || setup_realtime(&s).unwrap())
            .join()
            .unwrap();
        assert_consistent(&settings, &report);
        assert_eq!(report.lock_memory, StepOutcome::Skipped);
        assert_eq!(report.stack_prefault, StepOutcome::Skipped);
        assert_eq!(report.affinity, StepOutcome::Skipped);
        assert_eq!(report.dma_latency, StepOutcome::Skipped);
        assert!(!report.all_ok());
    }

    #[test]
    fn a_cpu_outside_the_allowed_set_fails_and_lists_the_set() {
        let allowed = allowed_cpus().expect("sched_getaffinity works on Linux");
        let settings = RtSettings {
            cpu: Some(4096),
            lock_memory: false,
            stack_prefault_bytes: 0,
            ..RtSettings::default()
        };
        let s = settings.clone();
        let report = std::thread::spawn(move || setup_realtime(&s).unwrap())
            .join()
            .unwrap();
        assert_consistent(&settings, &report);
        match &report.affinity {
            StepOutcome::Failed { errno, explanation } => {
                assert_eq!(*errno, libc::EINVAL);
                assert!(explanation.contains("CPU 4096"), "{explanation}");
                assert!(
                    explanation.contains(&format!("allowed set {}", format_cpu_list(&allowed))),
                    "{explanation}"
                );
            }
            other => panic!("expected a failure, got {other:?}"),
        }
        assert!(report.is_degraded());
        assert_eq!(report.status_bits() & AFFINITY_OK, 0);
        assert!(
            report.lines()[2].contains("FAILED"),
            "{}",
            report.lines()[2]
        );
    }

    #[test]
    fn a_required_setup_with_a_failure_is_an_error() {
        let settings = RtSettings {
            cpu: Some(4096),
            lock_memory: false,
            stack_prefault_bytes: 0,
            required: true,
            ..RtSettings::default()
        };
        let err = std::thread::spawn(move || setup_realtime(&settings).unwrap_err())
            .join()
            .unwrap();
        let text = err.to_string();
        assert!(text.contains("rt.required"), "{text}");
        assert!(text.contains("CPU 4096"), "{text}");
    }

    #[test]
    fn invalid_priority_is_reported_not_attempted() {
        let err = set_current_thread_fifo(0).unwrap_err();
        assert_eq!(err.errno, libc::EINVAL);
        assert!(err.explanation.contains("1..=99"), "{}", err.explanation);
    }

    #[test]
    fn an_oversized_stack_prefault_is_refused() {
        let err = std::thread::Builder::new()
            .stack_size(256 * 1024)
            .spawn(|| prefault_stack(1024 * 1024).unwrap_err())
            .unwrap()
            .join()
            .unwrap();
        assert!(
            err.explanation.contains("stack_size"),
            "{}",
            err.explanation
        );
    }

    #[test]
    fn throttling_note_explains_the_lost_time() {
        let note = throttling_note(950_000, 1_000_000).unwrap();
        assert!(note.contains("50000 us"), "{note}");
        assert!(note.contains("~50 ms/s"), "{note}");
        assert!(note.contains("sched_rt_runtime_us=-1"), "{note}");
        assert_eq!(throttling_note(-1, 1_000_000), None);
        assert_eq!(throttling_note(1_000_000, 1_000_000), None);
        // Whatever the machine says, reading it must not panic.
        let _ = rt_throttling_note();
    }

    #[test]
    fn cpu_lists_are_compressed() {
        assert_eq!(format_cpu_list(&[0, 1, 2, 3, 6, 8, 9]), "0-3,6,8-9");
        assert_eq!(format_cpu_list(&[1]), "1");
        assert_eq!(format_cpu_list(&[]), "(empty)");
    }

    #[test]
    fn status_bits_describe_each_step() {
        let text = describe_status_bits(MLOCK_OK | SCHED_FIFO_OK);
        assert!(text.contains("mlock yes"), "{text}");
        assert!(text.contains("SCHED_FIFO yes"), "{text}");
        assert!(text.contains("affinity no"), "{text}");
    }
}
