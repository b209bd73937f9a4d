//! Laps through the network's forward pass, for `sssmnet bench --profile`: where the inference
//! time goes, module by module. CPU tensors are computed eagerly, so the time between two marks is
//! the time of the operations between them (on CUDA the device is synchronised first). Each lap
//! has its wall time and the process's CPU time: with one intra-op thread the CPU time is the
//! module's cost even on a machine that other jobs share.

use std::time::{Duration, Instant};

use tch::Device;

#[derive(Debug, Clone, PartialEq)]
pub struct Lap {
    pub name: String,
    pub wall: Duration,
    pub cpu: Duration,
}

#[derive(Debug)]
pub struct Laps {
    device: Device,
    last: Option<(Instant, Duration)>,
    laps: Vec<Lap>,
}

/// CPU time of all the process's threads.
fn process_cpu_time() -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec it is given and nothing else.
    let ok = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) } == 0;
    if ok {
        Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
    } else {
        Duration::ZERO
    }
}

impl Laps {
    /// Marks are free: nothing is timed.
    pub fn off() -> Self {
        Self { device: Device::Cpu, last: None, laps: Vec::new() }
    }

    /// Times from now on.
    pub fn on(device: Device) -> Self {
        Self { device, last: Some((Instant::now(), process_cpu_time())), laps: Vec::new() }
    }

    /// Closes the lap since the previous mark under `name`.
    pub fn mark(&mut self, name: impl FnOnce() -> String) {
        if let Some((wall, cpu)) = self.last {
            if let Device::Cuda(i) = self.device {
                tch::Cuda::synchronize(i as i64);
            }
            let now = (Instant::now(), process_cpu_time());
            self.laps.push(Lap { name: name(), wall: now.0 - wall, cpu: now.1.saturating_sub(cpu) });
            self.last = Some(now);
        }
    }

    pub fn laps(&self) -> &[Lap] {
        &self.laps
    }
}
