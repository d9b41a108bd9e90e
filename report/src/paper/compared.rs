//! What the results page compares: for each learned row, its network and how it was trained
//! (read from its manifest), so a row whose name promises more than it is says so beside its
//! figures; and the detection figures of the methods with a fault module.

use std::fmt::Write as _;

use super::*;
use crate::detection::latches_before;

/// A learned method's network in one phrase, from its manifest's `config` (the agents'
/// `AgentConfig`, or SAC's `networks`).
fn network(config: &serde_json::Value) -> String {
    let agent_or_sac = config.get("networks").unwrap_or(config);
    let enc = &agent_or_sac["encoder"];
    let dims = |v: &serde_json::Value| -> Vec<u64> {
        v.as_array()
            .map(|a| a.iter().filter_map(serde_json::Value::as_u64).collect())
            .unwrap_or_default()
    };
    let cam = dims(&enc["camera_res"]);
    let camera = match cam.as_slice() {
        [w, h] => format!("camera {w}×{h}"),
        _ => "camera ?".into(),
    };
    let preset = agent_or_sac["preset"]
        .as_str()
        .or_else(|| config["preset"].as_str())
        .unwrap_or("?");
    let encoder = if enc["kind"].as_str() == Some("vit") {
        let (grid, patch) = (dims(&enc["lidar_grid"]), dims(&enc["lidar_patch"]));
        let lidar: u64 = grid
            .iter()
            .zip(&patch)
            .map(|(g, p)| g / p.max(&1))
            .product();
        let cp = enc["camera_patch"].as_u64().unwrap_or(1).max(1);
        let tokens = match cam.as_slice() {
            [w, h] => lidar + (w / cp) * (h / cp) + 2,
            _ => 0,
        };
        format!(
            "ViT {tokens} tokens, {} layers, d {}",
            enc["n_layers"], enc["d_model"]
        )
    } else {
        "CNN encoder".into()
    };
    let critic = match (
        config["actor_critic"]["use_lstm"].as_bool(),
        config["actor_critic"]["lstm_hidden"].as_u64(),
    ) {
        (Some(true), Some(h)) => format!(", LSTM critic {h}"),
        (Some(false), _) => ", MLP critic".into(),
        _ => String::new(),
    };
    let vae = if config["vae"].is_object() {
        ", VAE"
    } else {
        ""
    };
    format!("`{preset}`: {encoder}{critic}{vae}, {camera}")
}

/// How a learned file was trained and which stage of it ships, from its manifest.
fn recipe(manifest: &serde_json::Value) -> (String, String) {
    let stage = manifest["shipped_stage"].as_str().unwrap_or("final");
    let rl_steps = manifest["timesteps"].as_u64().unwrap_or(0);
    let family = match manifest["config"]["encoder"]["kind"].as_str() {
        Some("vit") => "vit-family",
        _ => "cnn-family",
    };
    let imitation = if manifest["imitation_from"].is_string() {
        format!("clone of the MPC teacher adopted from `imitation/{family}` (BC + DAgger)")
    } else {
        match manifest["bc_samples"].as_u64() {
            Some(n) if n > 0 => format!("{n} BC/DAgger samples of the MPC teacher"),
            _ => "no imitation".into(),
        }
    };
    let is_sac = manifest["method"].as_str() == Some(Method::SacCnn.name());
    let (rl, note) = match (is_sac, stage) {
        (true, "sac-start") => (
            format!("a {rl_steps}-step SAC phase was flown, not shipped"),
            "no SAC update ships: the row flies the SAC start (the imitation)".to_string(),
        ),
        (true, _) => (format!("{rl_steps} SAC steps"), String::new()),
        (false, "ppo-start") => (
            format!("a {rl_steps}-step PPO phase was flown, not shipped"),
            "no PPO update ships: the row flies the clone".to_string(),
        ),
        (false, _) => {
            let anchored = manifest["ppo"]["kl_to_start"]
                .as_f64()
                .map_or_else(String::new, |b| {
                    format!(", KL-anchored to the clone (β {b})")
                });
            (
                format!("{rl_steps} PPO steps{anchored}"),
                "mostly the clone: its PPO phase is ~0.5 % of the paper's 2·10⁶ steps".to_string(),
            )
        }
    };
    (format!("{imitation}; {rl}; ships `{stage}`"), note)
}

/// The page's "what each learned row is" table.
pub fn compared_table(inp: &PaperInputs) -> String {
    let mut s = String::from(
        "| method | network (preset) | training (imitation; RL; stage shipped) | what the row is |\n|---|---|---|---|\n",
    );
    for m in inp.result.methods.iter().map(|m| m.method) {
        if !m.needs_weights() {
            continue;
        }
        let path = manifest_path(inp.weights_dir, m.weights_method());
        let manifest = fs::read_to_string(&path)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
        let Some(mf) = manifest else {
            let _ = writeln!(s, "| {} | — | no readable manifest | — |", m.name());
            continue;
        };
        let (training, mut note) = recipe(&mf);
        if m.has_frame_monitors() {
            note = format!(
                "`{}`'s weights; the latch decides on the frame monitors, each channel against its own τ (docs/detector.md). {note}",
                m.weights_method().name()
            );
        }
        let _ = writeln!(
            s,
            "| {} | {} | {training} | {note} |",
            m.name(),
            network(&mf["config"])
        );
    }
    s
}

/// Detection by the fault modules: per fault type the detection rate with its interval and the
/// latency median and p90; per method the false latches per nominal flight-hour (latch events
/// before the onset, over the flight time before it) and the share of episodes with a latch
/// before the onset.
pub fn detection_table(result: &CampaignResult, dt: f32) -> String {
    let mut s = String::from(
        "| method | fault | detected / faults reached | rate % [95% CI] | latency median / p90 s | false latches per nominal flight-hour | episodes with a latch before the onset |\n|---|---|---|---|---|---|---|\n",
    );
    for m in &result.methods {
        let Ok(run) = &m.status else { continue };
        if !m.method.has_fault_module() {
            continue;
        }
        let (mut events, mut secs, mut early) = (0usize, 0f32, 0usize);
        for ep in &run.episodes {
            let end = ep.reset.faults.first().map_or(f32::INFINITY, |f| f.onset_s);
            let (e, t) = latches_before(&ep.rows, end, dt);
            events += e;
            secs += t;
            early += usize::from(e > 0);
        }
        let per_hour = if secs > 0.0 {
            format!("{:.1}", events as f32 / (secs / 3600.0))
        } else {
            "—".into()
        };
        let early_cell = format!("{early} / {}", run.episodes.len());
        for (kind, ms) in by_fault_type(&run.metrics) {
            let reached_n = ms.iter().filter(|x| reached(x)).count();
            let mut lat: Vec<f32> = ms.iter().filter_map(|x| x.detection_latency_s).collect();
            lat.sort_by(f32::total_cmp);
            let latency = if lat.is_empty() {
                "—".to_string()
            } else {
                format!(
                    "{:.2} / {:.2}",
                    percentile(&lat, 0.5),
                    percentile(&lat, 0.9)
                )
            };
            let _ = writeln!(
                s,
                "| {} | {kind} | {} / {reached_n} | {} | {latency} | {per_hour} | {early_cell} |",
                m.method.name(),
                lat.len(),
                wilson(lat.len(), reached_n).map_or_else(|| "—".into(), pct),
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RES-009: each learned row says what it is: the network from the manifest's config (the
    /// small ViT's 48 tokens, 2 layers, d 64, LSTM 64, camera 96×80), the recipe (an adopted
    /// clone, the RL steps, the stage shipped), and a SAC row that ships its start says that no
    /// SAC update ships.
    #[test]
    fn res_009_each_learned_row_names_its_network_and_recipe() {
        let ta: serde_json::Value = serde_json::from_str(
            r#"{"method": "ta-ppo", "imitation_from": "/tmp/x/imitation.safetensors", "bc_samples": 0,
                "timesteps": 10240, "shipped_stage": "final", "ppo": {"kl_to_start": 1.0},
                "config": {"preset": "small",
                  "actor_critic": {"use_lstm": true, "lstm_hidden": 64},
                  "encoder": {"kind": "vit", "camera_res": [96, 80], "camera_patch": 16,
                              "lidar_grid": [32, 32, 8], "lidar_patch": [8, 8, 8],
                              "n_layers": 2, "d_model": 64},
                  "vae": {"latent": 8}}}"#,
        )
        .unwrap();
        assert_eq!(
            network(&ta["config"]),
            "`small`: ViT 48 tokens, 2 layers, d 64, LSTM critic 64, VAE, camera 96×80"
        );
        let (training, note) = recipe(&ta);
        assert!(
            training.contains("adopted from `imitation/vit-family`"),
            "{training}"
        );
        assert!(
            training.contains("10240 PPO steps, KL-anchored to the clone (β 1)"),
            "{training}"
        );
        assert!(note.starts_with("mostly the clone"), "{note}");

        let sac: serde_json::Value = serde_json::from_str(
            r#"{"method": "sac-cnn", "bc_samples": 30458, "timesteps": 10240,
                "shipped_stage": "sac-start",
                "config": {"networks": {"preset": "small", "encoder": {"camera_res": [96, 80]}}}}"#,
        )
        .unwrap();
        let (training, note) = recipe(&sac);
        assert!(
            training.starts_with("30458 BC/DAgger samples"),
            "{training}"
        );
        assert!(note.starts_with("no SAC update ships"), "{note}");
        assert_eq!(
            network(&sac["config"]),
            "`small`: CNN encoder, camera 96×80"
        );
    }
}
