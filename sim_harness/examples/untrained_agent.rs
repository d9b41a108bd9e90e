//! Writes an untrained `small` agent for a method, so `aeronav calibrate` and `aeronav sil` can
//! be exercised end to end before trained weights exist:
//! `cargo run -p aeronav-sim --example untrained_agent -- ta-ppo /tmp/w 1`.

use aeronav_sim::sil::Method;
use models::config::{AgentConfig, Preset};
use models::Agent;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(name), Some(dir)) = (args.get(1), args.get(2)) else {
        return Err("usage: untrained_agent <method> <dir> [seed]".into());
    };
    let seed: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let method = Method::parse(name)?;
    let cfg = match method {
        Method::TaPpo => AgentConfig::ta_ppo(Preset::Small),
        Method::TaPpoNoVit => AgentConfig::without_vit(Preset::Small),
        Method::TaPpoNoLstm => AgentConfig::without_lstm(Preset::Small),
        Method::TaPpoNoVitNoLstm => {
            let mut c = AgentConfig::without_vit(Preset::Small);
            c.actor_critic.use_lstm = false;
            c
        }
        Method::TaPpoNoFdrm => {
            let mut c = AgentConfig::ta_ppo(Preset::Small);
            c.vae = None;
            c
        }
        Method::PpoCnn => AgentConfig::vanilla_ppo(Preset::Small),
        other => return Err(format!("`{}` has no on-policy agent", other.name()).into()),
    };
    let dir = std::path::Path::new(dir);
    std::fs::create_dir_all(dir)?;
    let path = method.weights_path(dir);
    Agent::new(&cfg, seed)?.save(&path)?;
    // A folder with a manifest records what is in it now (stack::manifest).
    stack::manifest::record_files(method, dir)?;
    println!("{}", path.display());
    Ok(())
}
