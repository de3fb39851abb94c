//! How the world advances: the lockstep advance and turns, the watchdog
//! that stops silent agents, and the clock task (the watchdog in lockstep,
//! the 50 Hz loop in realtime).

use std::time::{Duration, Instant};

use super::{Clock, Inner, ServerConfig, SimServer};

impl SimServer {
    /// Lockstep: advance while every live agent has acted for the current
    /// tick (several ticks at once while every agent holds its action).
    pub(super) fn try_advance(&self, g: &mut Inner) {
        if self.cfg.clock != Clock::Lockstep || g.done {
            return;
        }
        if g.tick == 0
            && g.agents.iter().filter(|a| a.claimed).count() < self.cfg.wait_for
            && g.started.elapsed() < self.cfg.start_grace
        {
            return;
        }
        let mut advanced = false;
        while !g.done
            && g.agents.iter().any(|a| a.live)
            && g.agents.iter().all(|a| !a.live || a.due > g.tick)
        {
            g.world.decision_step();
            Self::next_tick(&self.cfg, g);
            advanced = true;
        }
        if advanced {
            self.bump();
        }
    }

    /// Wakes every waiting answer to re-check its turn.
    pub(super) fn bump(&self) {
        self.progress_tx.send_modify(|n| *n = n.wrapping_add(1));
    }

    /// True when agent `idx`, due at the current tick, may be answered:
    /// always in realtime or when `in_turn` is off; in lockstep otherwise
    /// once every live agent below it that is due now has acted for this tick.
    fn turn_came(&self, g: &Inner, idx: usize, in_turn: bool) -> bool {
        !in_turn
            || self.cfg.clock != Clock::Lockstep
            || g.agents[..idx].iter().all(|a| !a.live || a.due > g.tick)
    }

    /// Waits (at most `limit`) until agent `idx` is due and, with
    /// `in_turn`, its turn came; or the world is done.
    pub(super) async fn wait_turn(&self, idx: usize, in_turn: bool, limit: Duration) {
        let mut rx = self.progress_tx.subscribe();
        let _ = tokio::time::timeout(limit, async {
            loop {
                rx.borrow_and_update();
                let ready = {
                    let g = self.lock();
                    g.done || (g.tick >= g.agents[idx].due && self.turn_came(&g, idx, in_turn))
                };
                if ready || rx.changed().await.is_err() {
                    return;
                }
            }
        })
        .await;
    }

    /// One tick passed: count it, deliver the radio's frames of the tick
    /// that ended, end holds whose wake condition fired.
    fn next_tick(cfg: &ServerConfig, g: &mut Inner) {
        g.tick += 1;
        if let Some(max) = cfg.max_ticks
            && g.tick >= max
        {
            g.done = true;
        }
        let tick = g.tick;
        let Inner {
            world,
            agents,
            radio,
            ..
        } = g;
        if let Some(r) = radio.as_mut() {
            r.deliver(world, agents, tick);
        }
        for i in 0..agents.len() {
            let a = &agents[i];
            let fired = a.due > tick
                && a.wake
                    .as_ref()
                    .is_some_and(|w| w.fired(world, agents, radio.as_mut(), i, tick));
            let a = &mut agents[i];
            if fired {
                a.due = tick;
            }
            if a.due <= tick {
                a.wake = None;
            }
        }
    }

    fn finish_tick(&self, g: &mut Inner) {
        Self::next_tick(&self.cfg, g);
        self.bump();
    }

    /// Mark agents silent past the timeout as stopped (an agent with no
    /// request being answered then gives its place up); lockstep may advance.
    fn watchdog(&self) {
        let mut g = self.lock();
        let now = Instant::now();
        let tick = g.tick;
        let mut changed = false;
        for i in 0..g.agents.len() {
            let a = &g.agents[i];
            let waiting_on = a.due <= tick;
            if a.live && waiting_on && now.duration_since(a.last_seen) > self.cfg.timeout {
                let place_free = a.in_flight == 0;
                tracing::info!(
                    agent = i,
                    tick,
                    place_free,
                    "agent silent past the timeout: stopped"
                );
                g.agents[i].live = false;
                g.world.set_action(i, [0.0; 3]);
                changed = true;
                if let Some(r) = &mut g.radio {
                    r.live_changed();
                }
            }
        }
        // Also re-checked at tick 0, where `start_grace` may just have run out.
        if changed || tick == 0 {
            self.try_advance(&mut g);
        }
        if changed {
            self.bump();
        }
    }

    /// The clock task: the watchdog in lockstep, the 50 Hz loop in realtime.
    pub async fn clock_loop(self) {
        match self.cfg.clock {
            Clock::Lockstep => {
                let period = (self.cfg.timeout / 8).max(Duration::from_millis(5));
                let mut iv = tokio::time::interval(period);
                iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                loop {
                    iv.tick().await;
                    self.watchdog();
                }
            }
            Clock::Realtime => {
                let dt = Duration::from_secs_f32(self.cfg.world.dt);
                let mut iv = tokio::time::interval(dt);
                iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
                loop {
                    iv.tick().await;
                    self.watchdog();
                    let mut g = self.lock();
                    if g.done {
                        continue;
                    }
                    g.world.physics_step();
                    if g.world
                        .steps()
                        .is_multiple_of(self.cfg.world.decision_steps as u64)
                    {
                        self.finish_tick(&mut g);
                    }
                }
            }
        }
    }
}
