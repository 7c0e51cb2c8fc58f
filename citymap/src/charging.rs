//! Charging pads and battery arithmetic (DESIGN.md §3, dynamic capability `c_i(t)`), shared
//! by the world, which drains and swaps batteries, and by every agent, which decides from its
//! own charge when it must go and charge.

use crate::city::City;
use crate::geom::{Vec2, v2};
use crate::scenario::{ChargingParams, FleetEntry};

/// Where the pads are: the scenario's list, each moved to the nearest free point of the grid
/// if it lies in a building; with an empty list, the free points nearest the four quadrants'
/// centres.
pub fn pad_positions(params: &ChargingParams, city: &City) -> Vec<Vec2> {
    let s = city.params.size_m;
    let wanted: Vec<Vec2> = if params.pads.is_empty() {
        [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)].iter().map(|&(x, y)| v2(x * s, y * s)).collect()
    } else {
        params.pads.iter().map(|p| v2(p[0], p[1])).collect()
    };
    wanted.into_iter().map(|p| city.grid.nearest_free(p).unwrap_or_else(|| city.nearest_free(p))).collect()
}

/// Capability `c_i(t)` of a UAV with static capability `c0` and charge share `charge`:
/// scaled by the charge that remains, zero while it heads to charge.
pub fn capability_now(c0: [f64; 3], charge: f64, returning: bool) -> [f64; 3] {
    if returning {
        return [0.0; 3];
    }
    let k = if charge.is_finite() { charge.clamp(0.0, 1.0) } else { 0.0 };
    c0.map(|c| c * k)
}

/// Can a UAV of type `f` with `charge` (share of capacity) fly `metres` at `speed`, hover
/// `hover_s` seconds, and still keep the `reserve` share? Always true without a battery.
pub fn can_afford(f: &FleetEntry, charge: f64, metres: f64, speed: f64, hover_s: f64, reserve: f64) -> bool {
    if !f.has_battery() {
        return true;
    }
    if !(metres.is_finite() && hover_s.is_finite()) {
        return false;
    }
    let seconds = metres / speed.max(0.1) + hover_s;
    let need = f.energy_j(metres, seconds) / (f.battery_kj * 1000.0);
    charge - reserve >= need
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::CityParams;
    use crate::scenario::{Capability, UavType};

    fn fleet(battery_kj: f64) -> FleetEntry {
        FleetEntry {
            kind: UavType::Patrol,
            count: 1,
            max_speed: 12.0,
            max_accel: 4.0,
            sensing_radius: 60.0,
            capability: Capability { patrol: 1.0, tracking: 0.0, inspection: 0.8 },
            battery_kj,
            drain_j_per_m: 5.0,
            hover_w: 150.0,
            start_charge_min: 1.0,
        }
    }

    #[test]
    fn default_pads_are_four_free_points_near_the_quadrant_centres() {
        let city = City::generate(&CityParams::default(), 1);
        let sut = pad_positions(&ChargingParams::default(), &city);
        assert_eq!(sut.len(), 4);
        for (p, c) in sut.iter().zip([v2(250.0, 250.0), v2(750.0, 250.0), v2(250.0, 750.0), v2(750.0, 750.0)]) {
            assert!(city.is_free(*p), "{p:?}");
            assert!((p - c).norm() < 60.0, "{p:?} far from {c:?}");
        }
    }

    #[test]
    fn capability_falls_with_the_charge_and_is_zero_while_returning() {
        assert_eq!(capability_now([1.0, 0.0, 0.8], 1.0, false), [1.0, 0.0, 0.8]);
        assert_eq!(capability_now([1.0, 0.0, 0.8], 0.5, false), [0.5, 0.0, 0.4]);
        assert_eq!(capability_now([1.0, 0.0, 0.8], 0.9, true), [0.0; 3]);
        assert_eq!(capability_now([1.0, 0.0, 0.8], f64::NAN, false), [0.0; 3]);
    }

    #[test]
    fn a_trip_is_affordable_only_while_the_charge_covers_it_and_the_reserve() {
        let f = fleet(90.0);
        // 1 km at 10 m/s: 5 kJ + 100 s × 150 W = 20 kJ, 0.222 of 90 kJ.
        assert!(can_afford(&f, 0.5, 1000.0, 10.0, 0.0, 0.1));
        assert!(!can_afford(&f, 0.3, 1000.0, 10.0, 0.0, 0.1));
        assert!(!can_afford(&f, 1.0, f64::INFINITY, 10.0, 0.0, 0.1));
        assert!(can_afford(&fleet(0.0), 0.0, 1e9, 10.0, 1e9, 0.5), "no battery, no limit");
    }
}
