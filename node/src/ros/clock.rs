//! `/clock` (`use_sim_time`), read on its own thread.

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;

use futures::StreamExt;
use sssmnet_msgs::rosgraph_msgs::Clock;

use crate::sync::stamp_ns;

/// /clock, read on its own thread while `use_sim_time` is on.
pub struct SimClock {
    latest_ns: Arc<AtomicI64>,
    stop: Option<futures::channel::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl SimClock {
    pub fn start(sub: ros2_client::Subscription<Clock>) -> std::io::Result<SimClock> {
        let latest_ns = Arc::new(AtomicI64::new(0));
        let latest = Arc::clone(&latest_ns);
        let (stop, mut stopped) = futures::channel::oneshot::channel::<()>();
        let thread = std::thread::Builder::new().name("sim-clock".into()).spawn(move || {
            futures::executor::block_on(async {
                let mut clock = Box::pin(sub.async_stream());
                loop {
                    futures::select! {
                        m = clock.select_next_some() => if let Ok((c, _)) = m {
                            latest.store(stamp_ns(c.clock.sec, c.clock.nanosec), Ordering::Relaxed);
                        },
                        _ = stopped => break,
                    }
                }
            })
        })?;
        Ok(SimClock { latest_ns, stop: Some(stop), thread: Some(thread) })
    }

    pub fn now_ns(&self) -> i64 {
        self.latest_ns.load(Ordering::Relaxed)
    }
}

impl Drop for SimClock {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
