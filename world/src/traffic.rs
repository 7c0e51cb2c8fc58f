//! TEMPORARY stub (replaced by the real traffic module).
use crate::city::{Axis, City};
use crate::geom::Vec2;
use crate::rng::Rng;

#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TrafficParams { pub vehicles: usize, pub pedestrians: usize, pub green_s: f64, pub yellow_s: f64, pub all_red_s: f64, pub vehicle_speed: f64, pub pedestrian_speed: f64 }
impl Default for TrafficParams { fn default() -> Self { Self { vehicles: 120, pedestrians: 400, green_s: 25.0, yellow_s: 3.0, all_red_s: 2.0, vehicle_speed: 10.0, pedestrian_speed: 1.4 } } }
#[derive(Clone, Debug, PartialEq)] pub struct TrafficLight { pub intersection: usize, pub pos: Vec2, pub offset_s: f64, pub fault_until: f64 }
#[derive(Clone, Debug, PartialEq)] pub struct Vehicle { pub id: u32, pub pos: Vec2, pub heading: Vec2, pub speed: f64, pub stalled_until: f64 }
#[derive(Clone, Debug, PartialEq)] pub struct Pedestrian { pub id: u32, pub pos: Vec2, pub speed: f64, pub hold_until: f64 }
#[derive(Clone, Debug, PartialEq)] pub struct Traffic { pub t: f64, pub lights: Vec<TrafficLight>, pub vehicles: Vec<Vehicle>, pub pedestrians: Vec<Pedestrian> }
impl Traffic {
  pub fn spawn(city: &City, params: &TrafficParams, rng: &mut Rng) -> Traffic {
    let _ = Axis::NorthSouth;
    let lights = city.intersections.iter().map(|i| TrafficLight { intersection: i.id, pos: i.pos, offset_s: 0.0, fault_until: 0.0 }).collect();
    let vehicles = (0..params.vehicles as u32).map(|id| { let i = &city.intersections[rng.below(city.intersections.len())]; Vehicle { id, pos: i.pos, heading: Vec2::new(1.0, 0.0), speed: 0.0, stalled_until: 0.0 } }).collect();
    let pedestrians = (0..params.pedestrians as u32).map(|id| { let i = &city.intersections[rng.below(city.intersections.len())]; Pedestrian { id, pos: i.pos, speed: 0.0, hold_until: 0.0 } }).collect();
    Traffic { t: 0.0, lights, vehicles, pedestrians }
  }
  pub fn step(&mut self, _city: &City, _params: &TrafficParams, dt: f64, _rng: &mut Rng) { self.t += dt; }
  pub fn vehicle(&self, id: u32) -> Option<&Vehicle> { self.vehicles.get(id as usize) }
  pub fn pedestrian(&self, id: u32) -> Option<&Pedestrian> { self.pedestrians.get(id as usize) }
}
