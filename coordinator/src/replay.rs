//! `coordfield replay TRACE`: one self-contained HTML page that animates a recorded run on a
//! canvas (the page is `assets/replay.html`; the run's data is embedded in it as JSON with
//! base64 typed arrays, so it needs no network and no file next to it).
//!
//! What is embedded, and how it is thinned so that a 600 s run of 20 UAVs stays small:
//! UAV positions every 0.5 s (the page interpolates), quantised to 1/65535 of the map edge
//! (1.5 cm on a 1 km map); vehicles every 1 s and pedestrians every 2 s, quantised alike;
//! light aspects, live tasks and metrics once per scene frame (1 s); φ every 5 s on a 20 m
//! grid, one byte per cell.

use std::path::Path;

use anyhow::Result;
use serde_json::{Value, json};
use world::trace::{TaskEvent, Trace};

use crate::figures::{PhiSampler, city_of};

/// The page template; `/*__DATA__*/` is replaced by the data.
static TEMPLATE: &str = include_str!("../assets/replay.html");

/// Seconds between embedded UAV positions.
pub const POSE_DT_S: f64 = 0.5;
/// Seconds between embedded φ frames.
pub const PHI_DT_S: f64 = 5.0;
/// Seconds between embedded pedestrian positions.
pub const PEDESTRIAN_DT_S: f64 = 2.0;

/// Write the replay page of `trace` to `path`; returns its size in bytes.
pub fn write_replay(trace: &Trace, path: &Path) -> Result<usize> {
    let page = replay_page(trace)?;
    crate::commands::write_file(path, &page)?;
    Ok(page.len())
}

/// The whole page for `trace`.
pub fn replay_page(trace: &Trace) -> Result<String> {
    let data = serde_json::to_string(&page_data(trace)?)?;
    // Inside <script> the data must not close the element.
    let data = data.replace("</", "<\\/");
    Ok(TEMPLATE.replacen("/*__DATA__*/", &data, 1))
}

/// Quantise a coordinate to 1/65535 of the map edge.
fn q(v: f32, size: f32) -> u16 {
    if !v.is_finite() || size <= 0.0 {
        return 0;
    }
    ((v / size).clamp(0.0, 1.0) * 65535.0).round() as u16
}

fn push_u16(out: &mut Vec<u8>, v: u16) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn r1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

fn r3(v: f64) -> Value {
    if v.is_finite() { json!((v * 1000.0).round() / 1000.0) } else { Value::Null }
}

/// The data of the page: what the run was, the city, and the thinned streams.
fn page_data(trace: &Trace) -> Result<Value> {
    let h = &trace.header;
    let size = h.city.size_m;
    let t_end = trace.ticks.last().map_or(0.0, |f| f.t);
    let scene_dt = f64::from(h.scene_every_ticks) * h.tick_s;
    Ok(json!({
        "format": 1,
        "meta": {
            "scenario": h.scenario, "algorithm": h.algorithm, "seed": h.seed, "n_uavs": h.uav_kinds.len(),
            "tick_s": h.tick_s, "t_end": t_end, "size_m": size, "comm_radius_m": h.comm_radius_m,
            "scene_dt": scene_dt, "kinds": h.uav_kinds, "sensing": h.uav_sensing_m,
        },
        "city": city_data(&h.city),
        "poses": pose_data(trace, size),
        "entities": entity_data(trace, size, scene_dt),
        "tasks": task_data(trace, size, scene_dt),
        "phi": phi_data(trace, scene_dt)?,
        "metrics": metric_data(trace),
    }))
}

/// Roads, buildings, parks, lights and landmarks, to 0.1 m.
fn city_data(g: &world::trace::CityGeometry) -> Value {
    let rect =
        |r: &[f32; 4]| json!([r1(f64::from(r[0])), r1(f64::from(r[1])), r1(f64::from(r[2])), r1(f64::from(r[3]))]);
    json!({
        "roads": g.roads.iter().map(|(ns, c, w)| json!([ns, r1(f64::from(*c)), r1(f64::from(*w))])).collect::<Vec<_>>(),
        "buildings": g.buildings.iter().map(rect).collect::<Vec<_>>(),
        "parks": g.parks.iter().map(rect).collect::<Vec<_>>(),
        "lights": g.lights.iter().map(|p| json!([r1(f64::from(p[0])), r1(f64::from(p[1]))])).collect::<Vec<_>>(),
        "landmarks": g.landmarks.iter().map(|(n, p)| json!([n, r1(f64::from(p[0])), r1(f64::from(p[1]))])).collect::<Vec<_>>(),
    })
}

/// UAVs every [`POSE_DT_S`]: exact multiples of it, so the page indexes frames by t / dt.
fn pose_data(trace: &Trace, size: f32) -> Value {
    let h = &trace.header;
    let n = h.uav_kinds.len();
    let pose_every = (POSE_DT_S / h.tick_s).round().max(1.0) as usize;
    let pose_frames: Vec<_> = trace.ticks.iter().step_by(pose_every).collect();
    let (mut xy, mut status) = (Vec::new(), Vec::new());
    for f in &pose_frames {
        for i in 0..n {
            let u = f.uavs.get(i);
            let p = u.map_or([0.0, 0.0], |u| u.pos);
            push_u16(&mut xy, q(p[0], size));
            push_u16(&mut xy, q(p[1], size));
            status.push(u.map_or(2, |u| (u.status & 3) | if u.serving { 4 } else { 0 }));
        }
    }
    json!({ "dt": pose_every as f64 * h.tick_s, "frames": pose_frames.len(), "xy": b64(&xy), "status": b64(&status) })
}

/// Vehicles every scene frame, pedestrians every [`PEDESTRIAN_DT_S`], light aspects.
fn entity_data(trace: &Trace, size: f32, scene_dt: f64) -> Value {
    let g = &trace.header.city;
    let ped_every = (PEDESTRIAN_DT_S / scene_dt).round().max(1.0) as usize;
    let entity_block = |frames: &[&world::trace::SceneFrame],
                        pick: &dyn Fn(&world::trace::SceneFrame) -> &[[f32; 2]]| {
        let count = frames.iter().map(|s| pick(s).len()).max().unwrap_or(0);
        let mut out = Vec::new();
        for s in frames {
            let items = pick(s);
            for j in 0..count {
                let p = items.get(j).copied().unwrap_or([0.0, 0.0]);
                push_u16(&mut out, q(p[0], size));
                push_u16(&mut out, q(p[1], size));
            }
        }
        (count, out)
    };
    let all_scenes: Vec<_> = trace.scenes.iter().collect();
    let ped_scenes: Vec<_> = trace.scenes.iter().step_by(ped_every).collect();
    let (n_veh, veh) = entity_block(&all_scenes, &|s| &s.vehicles);
    let (n_ped, ped) = entity_block(&ped_scenes, &|s| &s.pedestrians);
    let mut lights = Vec::with_capacity(trace.scenes.len() * g.lights.len());
    for s in &trace.scenes {
        lights.extend((0..g.lights.len()).map(|j| s.lights.get(j).copied().unwrap_or(world::trace::LIGHT_DARK)));
    }
    json!({
        "n_vehicles": n_veh, "vehicle_dt": scene_dt, "vehicle_frames": all_scenes.len(), "vehicles": b64(&veh),
        "n_pedestrians": n_ped, "pedestrian_dt": scene_dt * ped_every as f64, "pedestrian_frames": ped_scenes.len(),
        "pedestrians": b64(&ped), "light_dt": scene_dt, "light_frames": trace.scenes.len(), "lights": b64(&lights),
    })
}

/// Tasks: what each one is, and where the live ones are at each scene frame.
fn task_data(trace: &Trace, size: f32, scene_dt: f64) -> Value {
    let mut meta: Vec<(u32, u8, f64, f64, f32)> = Vec::new();
    for f in &trace.ticks {
        for e in &f.events {
            match e {
                TaskEvent::Released { id, kind, radius, .. } => meta.push((*id, *kind, f.t, f64::INFINITY, *radius)),
                TaskEvent::Completed { id } | TaskEvent::Expired { id } | TaskEvent::Withdrawn { id } => {
                    if let Some(m) = meta.iter_mut().find(|m| m.0 == *id) {
                        m.3 = f.t;
                    }
                }
                TaskEvent::FirstService { .. } => {}
            }
        }
    }
    let mut positions = Vec::new();
    for s in &trace.scenes {
        push_u16(&mut positions, s.tasks.len().min(usize::from(u16::MAX)) as u16);
        for t in s.tasks.iter().take(usize::from(u16::MAX)) {
            push_u16(&mut positions, t.id.min(u32::from(u16::MAX)) as u16);
            push_u16(&mut positions, q(t.pos[0], size));
            push_u16(&mut positions, q(t.pos[1], size));
            push_u16(&mut positions, (t.progress.clamp(0.0, 1.0) * 1000.0).round() as u16);
            push_u16(&mut positions, u16::from(t.covered));
        }
    }
    json!({
        "meta": meta.iter().map(|(id, kind, rel, end, radius)| json!([id, kind, r1(*rel), if end.is_finite() { json!(r1(*end)) } else { Value::Null }, r1(f64::from(*radius))])).collect::<Vec<_>>(),
        "dt": scene_dt, "frames": trace.scenes.len(), "positions": b64(&positions),
    })
}

/// φ every [`PHI_DT_S`] on a grid of two occupancy cells, normalised by its largest value.
fn phi_data(trace: &Trace, scene_dt: f64) -> Result<Value> {
    let city = city_of(trace)?;
    let mut sampler = PhiSampler::new(&city);
    let phi_every = (PHI_DT_S / scene_dt).round().max(1.0) as usize;
    let phi_scenes: Vec<_> = trace.scenes.iter().step_by(phi_every).collect();
    let step = 2;
    let mut grids = Vec::with_capacity(phi_scenes.len());
    for s in &phi_scenes {
        crate::interrupt::check()?;
        grids.push(sampler.sample(&s.tasks, step));
    }
    let phi_max = grids.iter().map(|g| g.max()).fold(0.0, f64::max);
    let size = trace.header.city.size_m;
    let (phi_nx, phi_ny, phi_cell) = grids.first().map_or((1, 1, f64::from(size)), |g| (g.nx, g.ny, g.cell));
    let mut phi = Vec::with_capacity(grids.len() * phi_nx * phi_ny);
    for grid in &grids {
        phi.extend(grid.values.iter().map(|v| {
            if phi_max > 0.0 && *v > 0.0 { ((v / phi_max) * 254.0).round().clamp(1.0, 255.0) as u8 } else { 0 }
        }));
    }
    Ok(json!({
        "nx": phi_nx, "ny": phi_ny, "cell": phi_cell, "dt": scene_dt * phi_every as f64, "frames": grids.len(),
        "max": phi_max, "values": b64(&phi),
    }))
}

/// The metrics once per scene frame.
fn metric_data(trace: &Trace) -> Value {
    let m = |f: &dyn Fn(&world::trace::MetricsSample) -> Value| -> Value {
        Value::Array(trace.scenes.iter().map(|s| f(&s.metrics)).collect())
    };
    json!({
        "t": Value::Array(trace.scenes.iter().map(|s| json!(r1(s.t))).collect()),
        "released": m(&|x| json!(x.tasks_released)), "completed": m(&|x| json!(x.tasks_completed)),
        "expired": m(&|x| json!(x.tasks_expired)), "live": m(&|x| json!(x.tasks_live)),
        "cr": m(&|x| r3(f64::from(x.completion_rate))), "ce": m(&|x| r3(f64::from(x.coverage_efficiency))),
        "jain": m(&|x| r3(f64::from(x.jain_index))), "uur": m(&|x| r3(f64::from(x.utilization))),
        "resp": m(&|x| r3(f64::from(x.response_time_mean_s))), "serving": m(&|x| json!(x.uavs_serving)),
        "minsep": m(&|x| r3(f64::from(x.min_separation_m))), "dist": m(&|x| r3(f64::from(x.distance_m) / 1000.0)),
    })
}

/// Standard base64 (RFC 4648, with padding), as the page's `atob` reads it.
pub fn b64(bytes: &[u8]) -> String {
    base64::Engine::encode(&base64::engine::general_purpose::STANDARD, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_rfc_vectors() {
        let sut = |s: &str| b64(s.as_bytes());
        assert_eq!(sut(""), "");
        assert_eq!(sut("f"), "Zg==");
        assert_eq!(sut("fo"), "Zm8=");
        assert_eq!(sut("foo"), "Zm9v");
        assert_eq!(sut("foobar"), "Zm9vYmFy");
    }
}
