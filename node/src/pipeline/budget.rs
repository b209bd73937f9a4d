//! The compute budget between inference and training on a shared CPU.
//!
//! - Time: the trainer computes (admissions and steps) for at most `online_learning.train_share`
//!   of wall time. After each stretch of compute it rests so that compute / (compute + rest) is
//!   the share; inference has the cores to itself in between.
//! - Threads: LibTorch's CPU kernels run on OpenMP (the PyTorch wheel ships libgomp), whose team
//!   size is a per-thread setting (`omp_set_num_threads` sets the calling thread's ICV), so the
//!   inference and trainer threads each set their own intra-op count. `at::set_num_threads` also
//!   stores a process-wide value that a thread adopts once, at its first query or kernel; each
//!   thread queries before it sets ([`use_intra_op_threads`]), so its own count sticks. The test
//!   `budget::tests::intra_op_threads_are_per_calling_thread` checks the mechanism, and
//!   `node/tests/train_budget.rs` counts the threads that actually run and their CPU time.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// How long the measured share and step rate look back.
pub const RATE_WINDOW: Duration = Duration::from_secs(30);

/// Sets the calling thread's intra-op threads (0: one per core). Called before each frame or
/// step: cheap, and a parameter change takes effect at once.
pub fn use_intra_op_threads(n: i64) {
    let n = if n > 0 { n } else { std::thread::available_parallelism().map_or(1, |c| c.get() as i64) };
    // Asking first matters: ATen adopts the process-wide count into the calling thread at its
    // first query or kernel (once per thread), which would undo a count set before it.
    if i64::from(tch::get_num_threads()) != n {
        tch::set_num_threads(n as i32);
    }
}

/// Sets the calling thread's scheduling niceness (Linux keeps one per thread): at 19 the
/// scheduler runs every other runnable thread of the node first and leaves this one the time they
/// do not use. Raising it needs no privilege, lowering it again does (so the parameter is read at
/// start-up). Returns the niceness in force.
pub fn set_thread_niceness(niceness: i64) -> std::io::Result<i64> {
    #[cfg(target_os = "linux")]
    {
        let niceness = niceness.clamp(-20, 19) as libc::c_int;
        // SAFETY: gettid and setpriority take and return plain integers and touch no memory.
        let tid = unsafe { libc::gettid() } as libc::id_t;
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, tid, niceness) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(i64::from(niceness))
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = niceness;
        Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "per-thread niceness is Linux's"))
    }
}

/// The rest after `busy` of compute that keeps the trainer at `share` of wall time.
pub fn rest_after(busy: Duration, share: f64) -> Duration {
    let share = share.clamp(0.01, 1.0);
    busy.mul_f64((1.0 - share) / share)
}

/// The least of its share a trainer yielding to inference keeps: under a flood inference is
/// always behind, and the trainer must still learn.
pub const YIELD_FLOOR: f64 = 0.25;
/// The part of its share a yielding trainer takes back at each step inference keeps up.
pub const YIELD_RECOVERY: f64 = 0.05;

/// Inference first (`online_learning.inference_priority`): while inference falls behind its input
/// (pairs superseded in the hand-off since the trainer's last step), the trainer's share halves at
/// each step, down to [`YIELD_FLOOR`] of the share set, and grows back by [`YIELD_RECOVERY`] of it
/// at each step without one. Off by default: the trainer's niceness
/// (`online_learning.train_niceness`) protects inference without costing steps (BENCHMARKS.md,
/// "Live adaptation", "The trainer at the lowest priority").
#[derive(Debug, Clone)]
pub struct InferencePriority {
    /// The share in force as a part of the share set, in [YIELD_FLOOR, 1].
    factor: f64,
    superseded_seen: Option<u64>,
    /// Steps after which the trainer cut its share.
    pub yields: u64,
}

impl Default for InferencePriority {
    fn default() -> Self {
        Self { factor: 1.0, superseded_seen: None, yields: 0 }
    }
}

impl InferencePriority {
    /// The share to rest by after a step, given the share `set`, the pairs superseded so far and
    /// whether inference has priority.
    pub fn share(&mut self, set: f64, superseded: u64, priority: bool) -> f64 {
        let behind = self.superseded_seen.is_some_and(|seen| superseded > seen);
        self.superseded_seen = Some(superseded);
        self.factor = if !priority {
            1.0
        } else if behind {
            self.yields += 1;
            (self.factor * 0.5).max(YIELD_FLOOR)
        } else {
            (self.factor + YIELD_RECOVERY).min(1.0)
        };
        set * self.factor
    }

    /// Forgets the pairs superseded so far (learning paused: pairs lost meanwhile are not the
    /// trainer's doing).
    pub fn reset(&mut self) {
        self.superseded_seen = None;
    }
}

/// Compute time and steps over a sliding window, for `/diagnostics`.
#[derive(Debug, Clone, Default)]
pub struct BudgetMeter {
    /// (when, cumulative compute seconds, cumulative steps), oldest first.
    samples: VecDeque<(Instant, f64, u64)>,
    busy_s: f64,
}

impl BudgetMeter {
    /// Records `busy` more compute, with `steps` taken so far in all.
    pub fn record(&mut self, busy: Duration, steps: u64) {
        let now = Instant::now();
        self.busy_s += busy.as_secs_f64();
        self.samples.push_back((now, self.busy_s, steps));
        // Keep one sample older than the window, so that the window is always covered.
        while self.samples.len() > 2 && now.duration_since(self.samples[1].0) > RATE_WINDOW {
            self.samples.pop_front();
        }
    }

    /// (share of wall time computed, steps per second) from the oldest sample in the window to
    /// now; NaN before two samples.
    pub fn rates(&self) -> (f64, f64) {
        match (self.samples.front(), self.samples.back()) {
            (Some(a), Some(b)) if self.samples.len() >= 2 => {
                let wall = a.0.elapsed().as_secs_f64().max(1e-9);
                ((b.1 - a.1) / wall, b.2.saturating_sub(a.2) as f64 / wall)
            }
            _ => (f64::NAN, f64::NAN),
        }
    }

    /// Starts over (learning paused: a pause is not a low share; a new share: measured from its
    /// start).
    pub fn reset(&mut self) {
        self.samples.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind, Tensor};

    #[test]
    fn rest_keeps_the_share() {
        let busy = Duration::from_millis(300);
        for share in [0.1, 0.25, 0.5, 1.0] {
            let rest = rest_after(busy, share);
            let got = busy.as_secs_f64() / (busy + rest).as_secs_f64();
            assert!((got - share).abs() < 1e-6, "{share}: {got}");
        }
        assert_eq!(rest_after(busy, 0.0), rest_after(busy, 0.01), "clamped, never a division by 0");
    }

    #[test]
    fn the_trainer_yields_while_inference_falls_behind_and_takes_its_share_back_after() {
        let mut p = InferencePriority::default();
        assert_eq!(p.share(0.8, 5, true), 0.8, "the first step has nothing to compare with");
        let behind: Vec<f64> = (1..=4).map(|i| p.share(0.8, 5 + i, true)).collect();
        assert_eq!(behind, [0.4, 0.2, 0.2, 0.2], "halved down to the floor");
        assert_eq!(p.yields, 4);
        let mut share = 0.2;
        for _ in 0..15 {
            share = p.share(0.8, 9, true);
        }
        assert!((share - 0.8).abs() < 1e-9, "recovered to the share set: {share}");
        p.share(0.8, 10, true);
        assert_eq!(p.share(0.5, 11, false), 0.5, "without priority the share set holds");
        p.reset();
        assert_eq!(p.share(0.5, 40, true), 0.5, "pairs lost while paused are not counted");
    }

    #[test]
    fn the_meter_reports_share_and_rate() {
        let mut m = BudgetMeter::default();
        assert!(m.rates().0.is_nan());
        m.record(Duration::ZERO, 0);
        std::thread::sleep(Duration::from_millis(200));
        m.record(Duration::from_millis(50), 4);
        let (share, rate) = m.rates();
        assert!((0.15..0.26).contains(&share), "{share}");
        assert!((12.0..20.5).contains(&rate), "{rate}");
    }

    /// CPU time of the calling thread.
    fn thread_cpu() -> Duration {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes the timespec it is given.
        assert_eq!(unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) }, 0);
        Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
    }

    /// Pins the calling thread to `cpu`.
    fn pin_to(cpu: usize) {
        // SAFETY: a zeroed cpu_set_t is an empty set; the calls read and write only it.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            assert_eq!(libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set), 0);
        }
    }

    /// The first CPU this process may run on.
    fn some_cpu() -> usize {
        // SAFETY: as in `pin_to`.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            assert_eq!(libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set), 0);
            (0..libc::CPU_SETSIZE as usize).find(|&c| libc::CPU_ISSET(c, &set)).unwrap()
        }
    }

    #[test]
    fn a_thread_at_niceness_19_gets_little_of_a_core_another_thread_wants() {
        // Two threads spin on one core for the same wall time, one at the trainer's niceness.
        let cpu = some_cpu();
        let barrier = std::sync::Arc::new(std::sync::Barrier::new(2));
        let spin = |niceness: i64| {
            let b = barrier.clone();
            std::thread::spawn(move || {
                pin_to(cpu);
                assert_eq!(set_thread_niceness(niceness).unwrap(), niceness);
                b.wait();
                let (t0, c0) = (Instant::now(), thread_cpu());
                while t0.elapsed() < Duration::from_millis(1500) {
                    std::hint::spin_loop();
                }
                thread_cpu() - c0
            })
        };
        let (background, foreground) = (spin(19), spin(0));
        let (background, foreground) = (background.join().unwrap(), foreground.join().unwrap());
        // CFS weighs niceness 19 at 15 against 1024 for 0: about 1.5 % of the core.
        assert!(
            background.as_secs_f64() < 0.2 * foreground.as_secs_f64(),
            "niceness 19 got {background:?} of CPU against {foreground:?} at 0"
        );
        assert!(foreground > Duration::from_millis(500), "the core was not shared as set up: {foreground:?}");
    }

    #[test]
    fn intra_op_threads_are_per_calling_thread() {
        // Two threads set different counts, interleaved; each keeps its own.
        let barrier = std::sync::Arc::new(std::sync::Barrier::new(2));
        let spawn = |n: i64| {
            let b = barrier.clone();
            std::thread::spawn(move || {
                use_intra_op_threads(n);
                b.wait();
                let x = Tensor::rand([64, 64], (Kind::Float, Device::Cpu));
                let _ = x.matmul(&x).sum(Kind::Float).double_value(&[]);
                b.wait();
                tch::get_num_threads()
            })
        };
        let (one, two) = (spawn(1), spawn(2));
        assert_eq!((one.join().unwrap(), two.join().unwrap()), (1, 2));
    }
}
