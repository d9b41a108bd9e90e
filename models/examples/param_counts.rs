//! Prints the parameter count of every network at both presets (docs/models.md quotes them).
//!
//! cargo run -p aeronav-models --release --example param_counts

use aeronav_models::config::{AgentConfig, Preset, SacConfig};
use aeronav_models::sac::SacNetworks;
use aeronav_models::Agent;

fn main() -> Result<(), aeronav_models::ModelError> {
    println!("| preset | network | parameters |");
    println!("|---|---|---:|");
    for (preset, name) in [(Preset::Paper, "paper"), (Preset::Small, "small")] {
        let ta = Agent::new(&AgentConfig::ta_ppo(preset), 0)?;
        let s = ta.store();
        let vanilla = Agent::new(&AgentConfig::vanilla_ppo(preset), 0)?;
        let sac = SacNetworks::new(&SacConfig::new(preset), 0)?;
        let rows = [
            ("ViT TPM (tokenizers + encoder)", s.num_params_under("vit.")),
            ("  of which encoder layers", s.num_params_under("vit.layer")),
            ("actor", s.num_params_under("actor.")),
            ("critic (LSTM + MLP)", s.num_params_under("critic.")),
            ("VAE detector", s.num_params_under("vae.")),
            ("TA-PPO total", s.num_params()),
            ("CNN encoder", vanilla.store().num_params_under("cnn.")),
            ("vanilla PPO total", vanilla.store().num_params()),
            (
                "SAC-CNN total (with target critics)",
                sac.store().num_params(),
            ),
        ];
        for (what, n) in rows {
            println!("| {name} | {what} | {n} |");
        }
    }
    Ok(())
}
