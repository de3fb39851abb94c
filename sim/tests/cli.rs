//! The real `lcx-sim` binary: `scenario` writes a map and a PNG; `serve`
//! answers on a port-0 socket and loads a map file; `serve --comms radio`
//! lends a radio, and a radio flag without it is refused.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[test]
fn scenario_writes_map_and_png_then_serve_loads_it() {
    let dir = std::env::temp_dir().join(format!("lcx-sim-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let map = dir.join("map.json");
    let png = dir.join("map.png");
    let out = Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
        .args([
            "scenario",
            "--seed",
            "4",
            "--obstacles",
            "10",
            "--destroy",
            "0.2",
            "--out",
        ])
        .arg(&map)
        .arg("--png")
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("landmarks") && stdout.contains("10 obstacles"),
        "{stdout}"
    );
    let m = lcx_sim::MapFile::load(&map).unwrap();
    assert_eq!(m.seed, 4);
    assert_eq!(m.obstacles.len(), 10);
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");

    // bad flags fail with a message
    let bad = Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
        .args(["scenario", "--mode", "nope"])
        .output()
        .unwrap();
    assert!(!bad.status.success());

    let res = serve_answers(&map, &m);
    std::fs::remove_dir_all(&dir).ok();
    res.unwrap();
}

/// `lcx-sim serve --map MAP` on port 0: its health and its world, which must
/// be `m`'s.
fn serve_answers(map: &std::path::Path, m: &lcx_sim::MapFile) -> Result<(), String> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
        .args(["serve", "--listen", "127.0.0.1:0", "--map"])
        .arg(map)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line.trim().rsplit(' ').next().unwrap().to_string();
    assert!(url.starts_with("http://127.0.0.1:"), "{line}");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let res: Result<(), String> = rt.block_on(async {
        let c = reqwest::Client::new();
        let h: lcx_proto::sim_api::Health = c
            .get(format!("{url}/healthz"))
            .send()
            .await
            .map_err(|e| e.to_string())?
            .json()
            .await
            .map_err(|e| e.to_string())?;
        assert_eq!(h.status, "ok");
        let w: lcx_proto::sim_api::WorldState = c
            .get(format!("{url}/world"))
            .send()
            .await
            .map_err(|e| e.to_string())?
            .json()
            .await
            .map_err(|e| e.to_string())?;
        assert_eq!(w.seed, 4);
        assert_eq!(w.landmarks.len(), m.landmarks.len());
        Ok(())
    });
    child.kill().ok();
    child.wait().ok();
    res
}

#[test]
fn grid_draws_either_layout_and_refuses_an_unknown_preset() {
    let dir = std::env::temp_dir().join(format!("lcx-sim-grid-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let grid = |extra: &[&str], png: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
            .args([
                "grid",
                "--seed",
                "7",
                "--obstacles",
                "10",
                "--destroy",
                "0.2",
            ])
            .args(["--x", "-104"])
            .args(["--y", "-82", "--heading", "150", "--png"])
            .arg(png)
            .args(extra)
            .output()
            .unwrap()
    };
    let (wide, narrow) = (dir.join("gs.png"), dir.join("lcx.png"));
    let out = grid(&["--drive", "unity", "--encoder", "gridsensor"], &wide);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let gs_line = String::from_utf8_lossy(&out.stdout).to_string();
    let out = grid(&["--encoder", "lcx"], &narrow);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lcx_line = String::from_utf8_lossy(&out.stdout).to_string();
    // the GridSensor scan reaches past 15 m: a landmark more than the lcx one
    assert!(gs_line.contains("4 landmarks (3 in sight"), "{gs_line}");
    assert!(lcx_line.contains("3 landmarks (3 in sight"), "{lcx_line}");
    for png in [&wide, &narrow] {
        assert_eq!(&std::fs::read(png).unwrap()[..4], b"\x89PNG");
    }
    for bad in [["--drive", "warp"], ["--encoder", "hex"]] {
        let out = grid(&bad, &wide);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(bad[1]) && err.contains("expected"), "{err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn serve_with_comms_radio_lends_the_radio_its_flags_describe() {
    let refused = Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
        .args(["serve", "--listen", "127.0.0.1:0", "--radio-loss", "0.2"])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("--radio-loss needs --comms radio"), "{err}");
    assert!(refused.stdout.is_empty(), "announced something");

    let mut child = Command::new(env!("CARGO_BIN_EXE_lcx-sim"))
        .args(["serve", "--listen", "127.0.0.1:0", "--seed", "4"])
        .args([
            "--comms",
            "radio",
            "--radio-range",
            "inf",
            "--radio-loss",
            "0",
        ])
        .args(["--radio-bytes-per-tick", "256", "--base=-10,5"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line.trim().rsplit(' ').next().unwrap().to_string();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let res: Result<(serde_json::Value, serde_json::Value), reqwest::Error> = rt.block_on(async {
        let c = reqwest::Client::new();
        let reg = c
            .post(format!("{url}/v1/register"))
            .json(&serde_json::json!({}));
        let reg = reg.send().await?.json().await?;
        let world = c.get(format!("{url}/world")).send().await?.json().await?;
        Ok((reg, world))
    });
    child.kill().ok();
    child.wait().ok();
    let (reg, world) = res.unwrap();
    assert_eq!(
        reg["radio"],
        serde_json::json!({"bytes_per_tick": 256, "burst_ticks": 10})
    );
    assert_eq!(
        world["radio"]["settings"],
        serde_json::json!({"range_m": null, "obstacle_factor": 0.5, "loss": 0.0,
                           "bytes_per_tick": 256, "base": [-10.0, 5.0]})
    );
    assert_eq!(world["radio"]["base_reach"], serde_json::json!([0]));
}
