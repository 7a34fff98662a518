//! The clock a haptic session runs on. [`RealClock`] is the machine's: the servo loop is
//! paced against it and the physics keeps up with it. [`SimClock`] is simulated, for tests
//! of the loop's logic whose results must not depend on how the OS schedules threads: the
//! servo loop advances it one period per tick, and each advance returns only once the
//! physics has caught up with the new time and is waiting for the next (lockstep), so a
//! session on it gives the same result on a quiet and on a busy machine.

use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// Time for a haptic session, s from its start.
pub trait Clock: Send + Sync {
    /// Seconds since the session's start.
    fn now_s(&self) -> f64;
    /// The physics side has nothing to do for about `s` seconds (it is ahead of the
    /// clock, or waits for the device's first pose).
    fn wait(&self, s: f64);
    /// The physics side has ended (nothing will wait any more).
    fn close(&self) {}
}

/// The machine's clock.
#[derive(Debug, Clone, Copy)]
pub struct RealClock {
    epoch: Instant,
}

impl RealClock {
    /// A clock starting now.
    pub fn start() -> Self {
        RealClock {
            epoch: Instant::now(),
        }
    }
}

impl Clock for RealClock {
    fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    fn wait(&self, s: f64) {
        std::thread::sleep(Duration::from_secs_f64(s.max(0.0)));
    }
}

#[derive(Default)]
struct SimState {
    time_s: f64,
    /// Bumped by every advance (a wait ends when it changes).
    generation: u64,
    /// The physics side is waiting for the next advance.
    idle: bool,
    closed: bool,
}

/// Called by each advance with the new time, before the physics sees it: test input (a
/// mouse drag every 16 ms of simulated time) without a thread of its own.
pub type AdvanceHook = Box<dyn FnMut(f64) + Send>;

/// A simulated clock driven by the servo loop (see the module documentation).
#[derive(Default)]
pub struct SimClock {
    state: Mutex<SimState>,
    woken: Condvar,
    hook: Mutex<Option<AdvanceHook>>,
}

impl SimClock {
    /// A clock at 0 s.
    pub fn new() -> Self {
        SimClock::default()
    }

    /// A clock at 0 s calling `hook` at every advance.
    pub fn with_hook(hook: AdvanceHook) -> Self {
        SimClock {
            hook: Mutex::new(Some(hook)),
            ..SimClock::default()
        }
    }

    /// Sets the time to `t_s`, wakes the physics, and returns once it waits again (it has
    /// done everything it can up to `t_s`) or has ended.
    pub fn advance_to(&self, t_s: f64) {
        if let Ok(mut h) = self.hook.lock()
            && let Some(h) = h.as_mut()
        {
            h(t_s);
        }
        let Ok(mut s) = self.state.lock() else {
            return;
        };
        s.time_s = t_s;
        s.generation += 1;
        s.idle = false;
        self.woken.notify_all();
        while !s.idle && !s.closed {
            s = match self.woken.wait(s) {
                Ok(g) => g,
                Err(_) => return,
            };
        }
    }
}

impl Clock for SimClock {
    fn now_s(&self) -> f64 {
        self.state.lock().map_or(0.0, |s| s.time_s)
    }

    /// Waits for the next advance, whatever `s` is: in simulated time nothing happens
    /// until then.
    fn wait(&self, _s: f64) {
        let Ok(mut s) = self.state.lock() else {
            return;
        };
        let g = s.generation;
        s.idle = true;
        self.woken.notify_all();
        while s.generation == g && !s.closed {
            s = match self.woken.wait(s) {
                Ok(g) => g,
                Err(_) => return,
            };
        }
    }

    fn close(&self) {
        if let Ok(mut s) = self.state.lock() {
            s.closed = true;
            self.woken.notify_all();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};

    #[test]
    fn the_sim_clock_runs_the_waiting_side_to_each_time_in_lockstep() {
        // The "physics" counts how far it got; after each advance it must have caught up.
        let clock = Arc::new(SimClock::new());
        let done = Arc::new(AtomicU64::new(0));
        let (c, d) = (clock.clone(), done.clone());
        let worker = std::thread::spawn(move || {
            loop {
                let target = (c.now_s() * 1000.0).round() as u64;
                while d.load(Ordering::SeqCst) < target {
                    d.fetch_add(1, Ordering::SeqCst);
                }
                if target >= 50 {
                    c.close();
                    return;
                }
                c.wait(1e-3);
            }
        });
        for n in 0..50u64 {
            clock.advance_to(n as f64 * 1e-3);
            assert_eq!(done.load(Ordering::SeqCst), n, "caught up at tick {n}");
        }
        clock.advance_to(0.05);
        worker.join().unwrap();
        // Closed: advancing returns at once.
        clock.advance_to(1.0);
        assert_eq!(clock.now_s(), 1.0);
    }
}
