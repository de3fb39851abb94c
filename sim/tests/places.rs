//! Places in the world over a real socket: clients that register and never
//! act give their places up after the silence timeout, so a real robot can
//! register; a lockstep world stops waiting for them, and waits for the
//! robot that took a place.

mod common;

use std::time::{Duration, Instant};

use common::*;
use lcx_proto::sim_api::{ActRequest, ActResponse, Health, RegisterResponse, WorldState};
use lcx_sim::server::{Clock, ServerConfig};

/// A world of two places, agents stopped after `silence`.
fn two_places(clock: Clock, silence: Duration) -> ServerConfig {
    ServerConfig {
        clock,
        max_agents: 2,
        timeout: silence,
        ..config(short_limits())
    }
}

async fn register(c: &reqwest::Client, base: &str) -> reqwest::Response {
    c.post(format!("{base}/v1/register"))
        .json(&serde_json::json!({"name": "robot"}))
        .send()
        .await
        .unwrap()
}

/// Registers, again every 100 ms while the world is full (409), for at
/// most [`DEADLINE`]; the registration, or the last refusal's status.
async fn register_when_a_place_frees(
    c: &reqwest::Client,
    base: &str,
) -> Result<RegisterResponse, u16> {
    let until = Instant::now() + DEADLINE;
    loop {
        let r = register(c, base).await;
        if r.status().is_success() {
            return Ok(r.json().await.unwrap());
        }
        if r.status() != 409 || Instant::now() > until {
            return Err(r.status().as_u16());
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn act(c: &reqwest::Client, base: &str, agent: u32) -> ActResponse {
    let r = c
        .post(format!("{base}/v1/act"))
        .json(&ActRequest::new(agent, [1.0, 0.0, 0.0]))
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    r.json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_that_register_and_never_act_give_their_places_to_a_robot() {
    for clock in [Clock::Lockstep, Clock::Realtime] {
        let sim = start(two_places(clock, Duration::from_millis(300))).await;
        let c = reqwest::Client::new();
        for _ in 0..2 {
            assert!(register(&c, &sim.base).await.status().is_success());
        }
        assert_eq!(
            register(&c, &sim.base).await.status(),
            409,
            "the world is full"
        );
        let robot = register_when_a_place_frees(&c, &sim.base)
            .await
            .unwrap_or_else(|status| panic!("{clock}: the robot was kept out ({status})"));
        assert!(robot.agent < 2);
        // the robot drives the world: nobody waits for the silent client
        let first = act(&c, &sim.base, robot.agent).await;
        let second = act(&c, &sim.base, robot.agent).await;
        assert!(second.tick > first.tick, "{clock}");
        let h: Health = c
            .get(format!("{}/healthz", sim.base))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert!(h.agents >= 1, "{h:?}");
        sim.stop().await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lockstep_world_waits_for_the_robot_that_took_a_place_not_the_silent_client() {
    // long enough for the newcomer's first act to come before it
    let sim = start(two_places(Clock::Lockstep, Duration::from_millis(1500))).await;
    let c = reqwest::Client::new();
    let robot: RegisterResponse = register(&c, &sim.base).await.json().await.unwrap();
    let silent: RegisterResponse = register(&c, &sim.base).await.json().await.unwrap();
    // answered once the silent client is stopped
    assert_eq!(act(&c, &sim.base, robot.agent).await.tick, 1);
    let newcomer = register_when_a_place_frees(&c, &sim.base)
        .await
        .unwrap_or_else(|status| panic!("the newcomer was kept out ({status})"));
    assert_eq!(newcomer.agent, silent.agent, "the silent client's place");
    assert_eq!(newcomer.tick, 1);
    let w: WorldState = c
        .get(format!("{}/world", sim.base))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        w.agents.len(),
        2,
        "no new body: the newcomer drives the old one"
    );
    assert_eq!(newcomer.start, w.agents[newcomer.agent as usize].pose);
    // tick 1 needs the newcomer now: the robot's act waits for it
    let waiting = tokio::spawn({
        let (c, base) = (c.clone(), sim.base.clone());
        async move { act(&c, &base, robot.agent).await }
    });
    let mut polls = 0;
    while !waiting.is_finished() && sim.sim.tick() == 1 && polls < 3 {
        tokio::time::sleep(Duration::from_millis(50)).await;
        polls += 1;
    }
    assert_eq!(sim.sim.tick(), 1, "the world went on without the newcomer");
    let theirs = act(&c, &sim.base, newcomer.agent).await;
    let ours = waiting.await.unwrap();
    assert_eq!((ours.tick, theirs.tick), (2, 2));
    sim.stop().await;
}
