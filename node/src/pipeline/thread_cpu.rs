//! The CPU time of this process's threads by role: how much of the shared cores inference and the
//! trainer got, and what ran beside them (the node's DDS and publishing threads; in `replay`, its
//! reading, scoring and bag writing). `/diagnostics` reports it over the last 30 s
//! ([`CpuWindow`]), `replay --realtime` over the whole run. Read from `/proc/self/task` on Linux;
//! elsewhere nothing is reported. The roles are the process's: two backends in one process (tests)
//! add up.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use super::live::{INFERENCE_THREAD, TRAINER_THREAD};

/// The roles, in the order they are reported.
pub const ROLES: [&str; 4] = ["inference", "trainer", "other", "exited"];

/// Cumulative CPU seconds (user and system) per role:
/// - `inference`, `trainer`: the live backend's threads and the threads each started (a new thread
///   inherits its creator's name);
/// - `other`: every other live thread (the replay's main thread, the output bag's compressors);
/// - `exited`: threads that ended, whose time the kernel keeps only in the process's total.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ThreadCpu(BTreeMap<&'static str, f64>);

impl ThreadCpu {
    /// The times so far (empty where `/proc` cannot be read).
    pub fn now() -> Self {
        let mut by_role = BTreeMap::new();
        #[cfg(target_os = "linux")]
        {
            // SAFETY: sysconf reads a constant of the system and touches no memory.
            let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
            let Some(total) = read_stat("/proc/self/stat") else { return Self(by_role) };
            let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return Self(by_role) };
            let mut live = 0.0;
            for task in tasks.flatten() {
                let Some((name, ticks_used)) = read_stat(task.path().join("stat")) else { continue };
                live += ticks_used;
                *by_role.entry(role(&name)).or_insert(0.0) += ticks_used / ticks as f64;
            }
            by_role.insert("exited", ((total.1 - live) / ticks as f64).max(0.0));
        }
        Self(by_role)
    }

    /// Cores used per role from `earlier` to `self`, `wall_s` seconds later: CPU seconds per
    /// second, 1 being one core's whole time.
    pub fn cores_since(&self, earlier: &Self, wall_s: f64) -> BTreeMap<String, f64> {
        if wall_s <= 0.0 || self.0.is_empty() {
            return BTreeMap::new();
        }
        let at = |t: &Self, role: &str| t.0.get(role).copied().unwrap_or(0.0);
        ROLES.iter().map(|r| (r.to_string(), ((at(self, r) - at(earlier, r)) / wall_s).max(0.0))).collect()
    }
}

/// Cores used per role over a sliding window, from samples taken at most once a second (a
/// sample reads a few dozen small files).
#[derive(Debug)]
pub struct CpuWindow {
    window: Duration,
    samples: VecDeque<(Instant, ThreadCpu)>,
}

impl CpuWindow {
    pub fn new(window: Duration) -> Self {
        Self { window, samples: VecDeque::new() }
    }

    /// Samples if the last sample is a second old, and returns the cores per role between the
    /// oldest sample of the window and the newest; empty until two samples a second apart.
    pub fn cores(&mut self) -> BTreeMap<String, f64> {
        let now = Instant::now();
        if self.samples.back().is_none_or(|(t, _)| now - *t >= Duration::from_secs(1)) {
            self.samples.push_back((now, ThreadCpu::now()));
        }
        // The oldest kept sample is the last one at least `window` old, so the span stays whole.
        while self.samples.get(1).is_some_and(|(t, _)| now - *t >= self.window) {
            self.samples.pop_front();
        }
        match (self.samples.front(), self.samples.back()) {
            (Some((t0, c0)), Some((t1, c1))) if t1 > t0 => c1.cores_since(c0, (*t1 - *t0).as_secs_f64()),
            _ => BTreeMap::new(),
        }
    }
}

/// A thread's role by its kernel name (`comm`: the name cut to 15 bytes).
#[cfg(target_os = "linux")]
fn role(comm: &str) -> &'static str {
    let kernel_name = |name: &'static str| &name[..name.len().min(15)];
    if comm == kernel_name(INFERENCE_THREAD) {
        "inference"
    } else if comm == kernel_name(TRAINER_THREAD) {
        "trainer"
    } else {
        "other"
    }
}

/// `comm` and utime + stime (ticks) of a `stat` file (`proc(5)`: fields 14 and 15, counted from
/// the pid; `comm` is in parentheses and may hold spaces, so fields are counted after its `)`).
#[cfg(target_os = "linux")]
fn read_stat(path: impl AsRef<std::path::Path>) -> Option<(String, f64)> {
    let stat = std::fs::read_to_string(path).ok()?;
    let (head, rest) = stat.rsplit_once(')')?;
    let comm = head.split_once('(')?.1.to_string();
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // After the `)`: state is field 3, so utime (14) and stime (15) are at 11 and 12.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((comm, utime + stime))
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;
    use std::time::Duration;

    /// This thread's own CPU time.
    fn thread_cpu_s() -> f64 {
        let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes the timespec it is given, which lives on this stack.
        unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
        t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
    }

    fn spent(t: &ThreadCpu, role: &str) -> f64 {
        t.0.get(role).copied().unwrap_or(0.0)
    }

    #[test]
    fn a_busy_thread_is_counted_under_its_role_and_an_ended_one_under_exited() {
        let before = ThreadCpu::now();
        let (busy_done, busy_wait) = std::sync::mpsc::channel::<()>();
        let (end, end_wait) = std::sync::mpsc::channel::<()>();
        let busy = std::thread::Builder::new()
            .name(INFERENCE_THREAD.into())
            .spawn(move || {
                // 0.3 s of its own CPU time, however busy the machine's other tests keep it.
                let mut x = 0u64;
                while thread_cpu_s() < 0.3 {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
                busy_done.send(()).unwrap();
                // Alive while measured: its time is the inference role's.
                let _ = end_wait.recv();
            })
            .unwrap();
        busy_wait.recv_timeout(Duration::from_secs(60)).unwrap();
        let during = ThreadCpu::now();
        let inference = spent(&during, "inference") - spent(&before, "inference");
        assert!((0.25..0.5).contains(&inference), "a thread that used 0.3 s: {before:?} then {during:?}");
        assert_eq!(spent(&during, "trainer"), spent(&before, "trainer"), "no trainer thread ran");
        end.send(()).unwrap();
        busy.join().unwrap();
        let after = ThreadCpu::now();
        assert!(spent(&after, "exited") - spent(&during, "exited") > 0.25, "{during:?} then {after:?}");
        assert_eq!(spent(&after, "inference"), spent(&before, "inference"), "{during:?} then {after:?}");
    }

    #[test]
    fn cores_are_cpu_seconds_per_second_of_wall_time() {
        let t = |i: f64, tr: f64| ThreadCpu(BTreeMap::from([("inference", i), ("trainer", tr), ("other", 1.0)]));
        let cores = t(12.0, 9.0).cores_since(&t(2.0, 1.0), 10.0);
        assert_eq!(cores["inference"], 1.0);
        assert_eq!(cores["trainer"], 0.8);
        assert_eq!((cores["other"], cores["exited"]), (0.0, 0.0));
        assert!(t(1.0, 1.0).cores_since(&t(0.0, 0.0), 0.0).is_empty(), "no wall time, no rate");
    }

    #[test]
    fn the_window_needs_two_samples_a_second_apart_and_forgets_what_is_older_than_it() {
        let mut w = CpuWindow::new(Duration::from_secs(3));
        assert!(w.cores().is_empty(), "one sample: no rate");
        assert!(w.cores().is_empty(), "a second call within the second takes no sample");
        std::thread::sleep(Duration::from_millis(1100));
        assert_eq!(
            w.cores().keys().map(String::as_str).collect::<Vec<_>>(),
            ["exited", "inference", "other", "trainer"]
        );
        for _ in 0..4 {
            std::thread::sleep(Duration::from_millis(1050));
            w.cores();
        }
        let (oldest, newest) = (w.samples.front().unwrap().0, w.samples.back().unwrap().0);
        assert!(newest - oldest >= Duration::from_secs(3), "the window spans its length");
        assert!(newest - oldest < Duration::from_secs(5), "older samples are dropped: {:?}", newest - oldest);
    }

    #[test]
    fn kernel_names_cut_to_15_bytes_match_their_role() {
        assert_eq!(role(&INFERENCE_THREAD[..INFERENCE_THREAD.len().min(15)]), "inference");
        assert_eq!(role(&TRAINER_THREAD[..TRAINER_THREAD.len().min(15)]), "trainer");
        assert_eq!(role("sssmnet"), "other");
        assert_eq!(role("sssmnet-"), "other");
        assert_eq!(role(""), "other");
    }
}
