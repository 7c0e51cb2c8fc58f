//! `coordfield map --gazetteer` (CONTRACT.md): every named place of the city with its
//! coordinates.

use anyhow::Result;
use serde_json::json;

use crate::args::CityArgs;
use crate::output::{OutputArgs, bad};

/// `coordfield map`.
#[derive(Debug, clap::Args)]
pub struct MapArgs {
    /// List every named place with its coordinates.
    #[arg(long)]
    pub gazetteer: bool,
    #[command(flatten)]
    pub scenario: CityArgs,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// The gazetteer of the scenario's city.
pub fn run(args: MapArgs) -> Result<()> {
    if !args.gazetteer {
        return Err(bad("map needs --gazetteer (the only view so far)"));
    }
    let sc = args.scenario.load("map")?;
    let city = citymap::city::City::generate(&sc.city, sc.seed);
    let places: Vec<serde_json::Value> = city
        .places
        .iter()
        .map(|p| {
            json!({
                "name": p.name,
                "kind": format!("{:?}", p.kind).to_lowercase(),
                "x": (p.pos.x * 10.0).round() / 10.0,
                "y": (p.pos.y * 10.0).round() / 10.0,
                "radius": p.radius,
            })
        })
        .collect();
    let doc = json!({ "seed": sc.seed, "size_m": sc.city.size_m, "places": places });
    args.output.print(&doc, |out| {
        out.line(format_args!("{} named places in the {} m city of seed {}:", places.len(), sc.city.size_m, sc.seed))?;
        for p in &places {
            out.line(format_args!(
                "  {:<34} {:<12} ({:>6.1}, {:>6.1})  r {:>4}",
                p["name"].as_str().unwrap_or(""),
                p["kind"].as_str().unwrap_or(""),
                p["x"].as_f64().unwrap_or(0.0),
                p["y"].as_f64().unwrap_or(0.0),
                p["radius"]
            ))?;
        }
        Ok(())
    })
}
