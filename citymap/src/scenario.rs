//! Scenario files (TOML): everything a run is made of, with no constants hidden in code.
//!
//! Parsing is pure (text in, value or error out); reading the file is the caller's job (at
//! most [`MAX_SCENARIO_BYTES`]). Every error is one line that names the key (its path, like
//! `fleet[1].max_speed`) and the line of the value that failed, found from the TOML spans.

use serde::{Deserialize, Serialize};

use crate::city::CityParams;

/// The built-in default scenario (the file `scenarios/default.toml` of the repository).
pub const DEFAULT_SCENARIO: &str = include_str!("../../scenarios/default.toml");

/// Longest scenario text accepted (bytes); callers cap their file reads at this too.
pub const MAX_SCENARIO_BYTES: usize = 1 << 20;

/// Longest scenario `name` accepted (characters): it is copied into every report.
pub const MAX_NAME_CHARS: usize = 200;

/// Longest lockstep wait for one tick's commands (ms): ten minutes.
pub const MAX_DEADLINE_MS: f64 = 600_000.0;

/// Longest instruction `text` accepted (bytes), as for an instruction on the command line.
pub const MAX_INSTRUCTION_BYTES: usize = 4096;

/// A whole scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, shown in reports.
    pub name: String,
    /// Seed of the city, the traffic and the emergent events.
    pub seed: u64,
    /// Episode length (s).
    pub duration_s: f64,
    /// Simulation step (s).
    pub tick_s: f64,
    /// Who hears whom, how late; the centralized baselines' ground station.
    #[serde(default)]
    pub radio: RadioParams,
    /// Charging pads and battery swaps (used when the fleet has batteries).
    #[serde(default)]
    pub charging: ChargingParams,
    #[serde(default)]
    pub city: CityParams,
    #[serde(default)]
    pub traffic: TrafficParams,
    /// The UAV fleet, one entry per type.
    pub fleet: Vec<FleetEntry>,
    #[serde(default)]
    pub field: FieldParams,
    #[serde(default)]
    pub tasks: TaskParams,
    #[serde(default)]
    pub events: EventRates,
    #[serde(default)]
    pub lockstep: LockstepParams,
    /// The allocation strategy (`coordfield` or a baseline).
    #[serde(default)]
    pub algorithm: Algorithm,
    #[serde(default)]
    pub planner: PlannerParams,
    /// The CBBA baseline's auction.
    #[serde(default)]
    pub cbba: CbbaParams,
    /// The Lloyd baseline's Voronoi cells and density.
    #[serde(default)]
    pub lloyd: LloydParams,
    /// Timed natural-language instructions.
    #[serde(default, rename = "instruction")]
    pub instructions: Vec<Instruction>,
}

/// Allocation strategies. Everything else (world, agents, kinematics, tasks, metrics) is the
/// same for all of them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// The coordination field, fully decentralized.
    #[default]
    Coordfield,
    /// Nearest-first greedy assignment on A* path cost (centralized).
    Astar,
    /// Ant colony optimisation over the assignment (centralized).
    Aco,
    /// Grey wolf optimiser (centralized).
    Gwo,
    /// Whale optimisation algorithm (centralized).
    Woa,
    /// Consensus-based bundle algorithm (decentralized).
    Cbba,
    /// Optimal one-task-per-UAV assignment per re-plan epoch (centralized).
    Hungarian,
    /// φ-weighted Voronoi centroids (decentralized).
    Lloyd,
}

impl Algorithm {
    /// Every strategy, in report order.
    pub const ALL: [Algorithm; 8] = [
        Algorithm::Coordfield,
        Algorithm::Astar,
        Algorithm::Aco,
        Algorithm::Gwo,
        Algorithm::Woa,
        Algorithm::Cbba,
        Algorithm::Hungarian,
        Algorithm::Lloyd,
    ];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Coordfield => "coordfield",
            Algorithm::Astar => "astar",
            Algorithm::Aco => "aco",
            Algorithm::Gwo => "gwo",
            Algorithm::Woa => "woa",
            Algorithm::Cbba => "cbba",
            Algorithm::Hungarian => "hungarian",
            Algorithm::Lloyd => "lloyd",
        }
    }

    /// Parse a command-line name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.name() == name)
    }

    /// Does a central planner in the coordinator assign tasks?
    pub fn is_centralized(self) -> bool {
        matches!(self, Algorithm::Astar | Algorithm::Aco | Algorithm::Gwo | Algorithm::Woa | Algorithm::Hungarian)
    }
}

/// The centralized planners: when they re-plan, their shared cost (horizon, hysteresis) and
/// each metaheuristic's search parameters. `docs/guide/allocators.md` gives each key's
/// meaning and a sensible tuning range.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerParams {
    /// Re-plan at least this often (s), and whenever the set of plan items (live tasks and
    /// patrol sectors with open cells) changes.
    pub replan_s: f64,
    /// Horizon (s) of the waiting cost: leaving item j unserved costs `w_j · horizon`.
    pub horizon_s: f64,
    /// Hysteresis: seconds of travel taken off the cost of a UAV's current assignment, so
    /// that a marginally cheaper alternative does not pull it away.
    pub keep_s: f64,
    /// ACO: ants per iteration.
    pub aco_ants: u32,
    /// ACO: iterations.
    pub aco_iterations: u32,
    /// ACO: pheromone exponent α.
    pub aco_alpha: f64,
    /// ACO: heuristic exponent β.
    pub aco_beta: f64,
    /// ACO: evaporation rate ρ.
    pub aco_rho: f64,
    /// GWO: pack size.
    pub gwo_wolves: u32,
    /// GWO: iterations.
    pub gwo_iterations: u32,
    /// WOA: pod size.
    pub woa_whales: u32,
    /// WOA: iterations.
    pub woa_iterations: u32,
    /// The planner assigns only UAVs whose telemetry reached the ground station within this
    /// many seconds (s); one heard longer ago is presumed gone (out of range, lost, flat).
    pub telemetry_horizon_s: f64,
    /// Fault injection: the planner dies at this sim time (s) without a word; the UAVs keep
    /// their last assignment (`coordfield chaos --kill-planner-at`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kill_at_s: Option<f64>,
}

impl Default for PlannerParams {
    fn default() -> Self {
        Self {
            replan_s: 5.0,
            horizon_s: 300.0,
            keep_s: 15.0,
            aco_ants: 20,
            aco_iterations: 30,
            aco_alpha: 1.0,
            aco_beta: 2.0,
            aco_rho: 0.1,
            gwo_wolves: 20,
            gwo_iterations: 40,
            woa_whales: 20,
            woa_iterations: 40,
            telemetry_horizon_s: 10.0,
            kill_at_s: None,
        }
    }
}

/// The CBBA baseline's auction (Choi, Brunet & How 2009).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CbbaParams {
    /// Most plan items (tasks, patrol sectors) in one agent's bundle.
    pub bundle_len: u32,
    /// Score discount λ per second of arrival time along the bundle's path.
    pub discount_per_s: f64,
}

impl Default for CbbaParams {
    fn default() -> Self {
        Self { bundle_len: 3, discount_per_s: 0.98 }
    }
}

/// The Lloyd baseline's Voronoi cells and density (Cortés et al. 2004).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LloydParams {
    /// A UAV's Voronoi cell reaches this share of the radio range, clamped to
    /// [`LloydParams::REACH_MIN_M`]..[`LloydParams::REACH_MAX_M`].
    pub reach_share: f64,
    /// σ (m) of a point task's density source, and the least σ of a patrol area's (half its
    /// radius otherwise).
    pub point_sigma_m: f64,
}

impl LloydParams {
    /// Shortest reach of a Voronoi cell (m).
    pub const REACH_MIN_M: f64 = 50.0;
    /// Longest reach of a Voronoi cell (m).
    pub const REACH_MAX_M: f64 = 200.0;

    /// How far a cell reaches with a radio range of `comm_radius_m`.
    pub fn reach_m(&self, comm_radius_m: f64) -> f64 {
        (comm_radius_m * self.reach_share).clamp(Self::REACH_MIN_M, Self::REACH_MAX_M)
    }
}

impl Default for LloydParams {
    fn default() -> Self {
        Self { reach_share: 0.4, point_sigma_m: 50.0 }
    }
}

/// UAV type names in scenario files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UavType {
    Patrol,
    Tracking,
}

impl UavType {
    /// The wire code of [`ipc_types::uav_kind`].
    pub fn code(self) -> u8 {
        match self {
            UavType::Patrol => ipc_types::uav_kind::PATROL,
            UavType::Tracking => ipc_types::uav_kind::TRACKING,
        }
    }
}

/// One type of UAV in the fleet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetEntry {
    #[serde(rename = "type")]
    pub kind: UavType,
    pub count: usize,
    pub max_speed: f64,
    pub max_accel: f64,
    pub sensing_radius: f64,
    /// Capability per task type.
    pub capability: Capability,
    /// Battery capacity (kJ); 0 = no battery model (the UAV never runs down).
    #[serde(default)]
    pub battery_kj: f64,
    /// Energy drawn per metre flown (J/m), on top of `hover_w`.
    #[serde(default)]
    pub drain_j_per_m: f64,
    /// Power drawn while aloft, hovering or not (W).
    #[serde(default)]
    pub hover_w: f64,
    /// Each UAV of this type starts with a charge drawn (seeded) from `[start_charge_min, 1]`
    /// of its capacity, so that a fleet does not all need charging at once.
    #[serde(default = "full")]
    pub start_charge_min: f64,
}

fn full() -> f64 {
    1.0
}

impl FleetEntry {
    /// Does this type carry a battery that runs down?
    pub fn has_battery(&self) -> bool {
        self.battery_kj > 0.0
    }

    /// Energy (J) to fly `metres` taking `seconds`.
    pub fn energy_j(&self, metres: f64, seconds: f64) -> f64 {
        self.drain_j_per_m * metres + self.hover_w * seconds
    }
}

/// Capability of a UAV type per task type, each in [0, 1]. Zero means it cannot serve it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Capability {
    pub patrol: f64,
    pub tracking: f64,
    pub inspection: f64,
}

impl Capability {
    /// As an array indexed by [`ipc_types::task_kind`].
    pub fn as_array(&self) -> [f64; 3] {
        [self.patrol, self.tracking, self.inspection]
    }
}

/// The coordination field's parameters (DESIGN.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FieldParams {
    /// Attraction strength k of `F_task` (1/s).
    pub k: f64,
    /// Viscosity ν (1/s, SPH velocity smoothing).
    pub nu: f64,
    /// Pressure coefficient κ of `p = κ ρ_uav` (m²/s²).
    pub kappa: f64,
    /// Default influence radius σ of a point task (m).
    pub sigma: f64,
    /// Vortex influence radius r0 (m).
    pub r0: f64,
    /// Gain that gives the circulation Γ its units (m²/s).
    pub gamma_gain: f64,
    /// Smoothing length h of the UAV density kernel (m).
    pub density_h: f64,
    /// Urgency diffuses while a task waits: `σ_j² = σ² + 2 D t_unserved` (m²/s).
    pub sigma_diffusion: f64,
    /// Idle UAVs spread until their neighbours are this far (m).
    pub idle_spread_m: f64,
    /// Weight of one sweep cell of a patrol area, as a share of the area's urgency: below 1
    /// point tasks (inspection, tracking) take precedence over sweeping.
    pub patrol_cell_weight: f64,
    /// Neighbours closer than this push apart directly (m); 0 switches it off.
    pub separation_m: f64,
    /// Distance at which a UAV starts to slow for its attractor (m).
    pub slow_radius: f64,
    /// Re-plan the geodesic distances every this many ticks.
    pub replan_ticks: u32,
    /// Commitment: the attractor targeted last tick stays the target while its log term is
    /// within this margin of the best (0: always the best; no flipping between near-equals).
    pub commit_margin: f64,
    /// Terms that can be switched off (the ablation).
    pub vortex: bool,
    pub pressure: bool,
    pub viscosity: bool,
    pub type_matching: bool,
    pub workload: bool,
    /// Geodesic (through free space) distances in φ; off = Euclidean (the wall trap).
    pub geodesic: bool,
    /// Claims under delay (issue 23): a claim is judged by its age beyond what its relays'
    /// links explain, and a contest goes to the earliest expected finish (ties by id); off =
    /// the fixed age of 10 ticks and serving-then-nearer of before.
    pub claim_timing: bool,
    /// Under `claim_timing`, a contest goes to the earliest expected finish (each heard claim
    /// against this agent's own claim of the same tick), ties by id; off (the default), to
    /// the shorter distance, ties by id. A serving claim beats an approaching one either way.
    /// Measured (issue 23): a stale finish time flatters its holder, so two claimants can
    /// both defer; a stale distance is pessimistic, so at worst both pursue.
    pub claim_finish: bool,
    /// A neighbour's state, as old as the radio makes it, is carried along its velocity to
    /// the present (never past its target) for keeping clear of it (the separation stage);
    /// who serves what is still decided from what the neighbours said.
    pub dead_reckoning: bool,
    /// Finish what is started: an area's urgency is shared over its open sectors (2 × 2
    /// blocks of cells), so each of the last cells pulls harder, as the planners share it.
    pub finish_areas: bool,
    /// Beyond σ, a point task's pull falls with the path time to it (its log term by one per
    /// `tail_s` seconds of flight) instead of with the square of the distance, so a task far
    /// from everyone keeps a pull; 0 = the Gaussian to the end.
    pub tail_s: f64,
    /// Choose under scarcity: a point task that cannot be finished before its deadline pulls
    /// nobody, and while the believed demand exceeds what the UAVs in reach can serve, a
    /// point task's weight is divided by `1 + remaining service / scarcity_s`.
    pub scarcity: bool,
    /// The service time (s) that halves a task's weight under scarcity.
    pub scarcity_s: f64,
    /// How far a UAV looks (m, issue 24): tasks whose area lies farther than this in a
    /// straight line are not in its field (nor pads, while a nearer one is), and its distance
    /// field is searched out to 1.5 times
    /// this (farther counts as unreachable), so that a decision's cost follows the work
    /// near it, not the city's size; 0 (the default) = the whole city.
    pub horizon_m: f64,
}

impl Default for FieldParams {
    fn default() -> Self {
        Self {
            k: 2.0,
            nu: 0.1,
            kappa: 30.0,
            sigma: 150.0,
            r0: 30.0,
            gamma_gain: 400.0,
            density_h: 40.0,
            sigma_diffusion: 0.0,
            idle_spread_m: 250.0,
            patrol_cell_weight: 0.15,
            separation_m: 8.0,
            slow_radius: 30.0,
            replan_ticks: 20,
            commit_margin: 0.5,
            vortex: true,
            pressure: true,
            viscosity: true,
            type_matching: true,
            workload: true,
            geodesic: true,
            claim_timing: true,
            claim_finish: false,
            dead_reckoning: true,
            finish_areas: true,
            tail_s: 60.0,
            scarcity: true,
            scarcity_s: 60.0,
            horizon_m: 0.0,
        }
    }
}

/// Task lifecycle parameters (DESIGN.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskParams {
    /// Urgency grows by this share of the base weight per second unserved.
    pub aging_per_s: f64,
    /// Urgency stops growing at this multiple of the base weight.
    pub max_urgency_factor: f64,
    /// Share of the urgency consumed by service (at full progress).
    pub consumed_share: f64,
    /// Default time from release to deadline (s).
    pub deadline_s: f64,
    /// Inspection: dwell needed within the service radius (s).
    pub inspection_dwell_s: f64,
    /// Inspection: service radius (m).
    pub inspection_radius: f64,
    /// A UAV counts as hovering below this speed (m/s).
    pub hover_speed: f64,
    /// Tracking: time the target must stay within a tracking UAV's sensing radius (s).
    pub tracking_time_s: f64,
    /// Patrol: share of the area's cells that must be swept.
    pub patrol_coverage: f64,
    /// Most tasks alive at once (new ones beyond this wait).
    pub max_live: usize,
    /// Tracking: the ground sensor reports the target's position every this many seconds
    /// (in the task broadcast); between reports only UAVs that see it know where it is.
    pub target_report_s: f64,
}

impl Default for TaskParams {
    fn default() -> Self {
        Self {
            aging_per_s: 0.01,
            max_urgency_factor: 3.0,
            consumed_share: 0.5,
            deadline_s: 300.0,
            inspection_dwell_s: 30.0,
            inspection_radius: 30.0,
            hover_speed: 5.0,
            tracking_time_s: 60.0,
            patrol_coverage: 0.9,
            max_live: ipc_types::MAX_TASKS,
            target_report_s: 5.0,
        }
    }
}

/// Emergent events, per minute of simulated time (Poisson).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EventRates {
    /// Crowd gatherings (an inspection task at the crowd).
    pub crowd_per_min: f64,
    /// Traffic incidents (a stalled vehicle, inspected).
    pub incident_per_min: f64,
    /// Signal faults (a dark traffic light, inspected).
    pub signal_fault_per_min: f64,
    /// Suspicious vehicles (a tracking task following one).
    pub suspect_per_min: f64,
    /// Weight of emergent tasks.
    pub weight: f64,
    /// No new emergent events after this sim time (s), so the episode can wind down.
    pub until_s: f64,
}

impl EventRates {
    /// The same events, every rate multiplied by `factor` (weights and the cut-off unchanged).
    pub fn scaled(self, factor: f64) -> Self {
        Self {
            crowd_per_min: self.crowd_per_min * factor,
            incident_per_min: self.incident_per_min * factor,
            signal_fault_per_min: self.signal_fault_per_min * factor,
            suspect_per_min: self.suspect_per_min * factor,
            ..self
        }
    }
}

impl Default for EventRates {
    fn default() -> Self {
        Self {
            crowd_per_min: 0.3,
            incident_per_min: 0.3,
            signal_fault_per_min: 0.2,
            suspect_per_min: 0.4,
            weight: 0.5,
            until_s: f64::MAX,
        }
    }
}

/// The radio every UAV and the ground station obey (DESIGN.md §2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadioParams {
    /// Agents hear neighbours only within this radius (m).
    pub comm_radius_m: f64,
    /// Probability that one message is lost, per tick and pair: neighbour states, and the
    /// ground station's assignments alike.
    pub packet_loss: f64,
    /// Neighbour states arrive this many ticks late: at tick k an agent hears the states of
    /// tick k − 1 − `latency_ticks`.
    pub latency_ticks: u32,
    /// The centralized baselines' ground station: where it stands (m) ...
    pub station: [f64; 2],
    /// ... and how far it reaches (m): a UAV farther away receives no assignment and keeps
    /// its last one.
    pub station_range_m: f64,
    /// An assignment reaches a UAV this many ticks after the tick it was planned from (the
    /// plan of tick k is used at tick k + 1 + `assignment_latency_ticks`).
    pub assignment_latency_ticks: u32,
    /// The uplink: a UAV within `station_range_m` of the station sends its state (telemetry,
    /// completion reports) to the ground station, where it arrives this many ticks later (the
    /// state of tick k arrives at tick k + 1 + `uplink_latency_ticks`), minus the radio's loss.
    pub uplink_latency_ticks: u32,
    /// Bursty loss (a Gilbert–Elliott channel, issue 23): each UAV's radio is in a *good*
    /// or a *bad* (faded) state, a Markov chain stepped every tick. A good one enters the bad
    /// state with this probability per tick; 0 (the default) = no bursts, `packet_loss` alone.
    pub burst_enter: f64,
    /// A bad one returns to good with this probability per tick (mean burst `1 / burst_exit`
    /// ticks).
    pub burst_exit: f64,
    /// The loss of a message while either end is bad (`packet_loss` while both are good; the
    /// ground station is always good).
    pub burst_loss: f64,
}

/// The hash tag of the fade chain's draws (no UAV id, tick or receiver collides with it in
/// the other draws' positions).
const FADE_TAG: u64 = 0xFADE_FADE_FADE_FADE;

/// One UAV's Gilbert–Elliott fade state, as a pure function of `(seed, id, tick)`: stepped
/// by [`Fade::at`] to any later tick; every holder of a chain for the same UAV agrees.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fade {
    /// The state at tick `next − 1` (good before tick 0).
    bad: bool,
    /// The first tick not yet stepped.
    next: u64,
}

impl Fade {
    /// Is UAV `id`'s radio faded at tick `tick`? Ticks must not go back (an earlier one
    /// answers with the state already reached).
    pub fn at(&mut self, r: &RadioParams, seed: u64, id: u64, tick: u64) -> bool {
        if r.burst_enter <= 0.0 {
            return false;
        }
        while self.next <= tick {
            let u = crate::rng::hash_unit(&[seed, self.next, id, FADE_TAG]);
            self.bad = if self.bad { u >= r.burst_exit } else { u < r.burst_enter };
            self.next += 1;
        }
        self.bad
    }
}

/// Longest radio latency a scenario may ask for (ticks); the state boards keep this many
/// slots plus two.
pub const MAX_LATENCY_TICKS: u32 = 100;

impl Default for RadioParams {
    fn default() -> Self {
        Self {
            comm_radius_m: 400.0,
            packet_loss: 0.0,
            latency_ticks: 0,
            station: [500.0, 500.0],
            station_range_m: 1000.0,
            assignment_latency_ticks: 0,
            uplink_latency_ticks: 5,
            burst_enter: 0.0,
            burst_exit: 1.0,
            burst_loss: 1.0,
        }
    }
}

impl RadioParams {
    /// The longest a state waits on its board before its last reader takes it: the
    /// neighbours' latency or the uplink's, whichever is longer (ticks).
    pub fn longest_latency_ticks(&self) -> u32 {
        self.latency_ticks.max(self.uplink_latency_ticks)
    }

    /// The loss of one message, when either end's radio is faded or not.
    pub fn loss(&self, faded: bool) -> f64 {
        if faded { self.burst_loss } else { self.packet_loss }
    }

    /// The long-run mean loss of a link between a UAV and the station (one fading end):
    /// the bad state's share `enter / (enter + exit)` at `burst_loss`, the rest at `packet_loss`.
    pub fn mean_loss(&self) -> f64 {
        if self.burst_enter <= 0.0 {
            return self.packet_loss;
        }
        let bad = self.burst_enter / (self.burst_enter + self.burst_exit);
        bad * self.burst_loss + (1.0 - bad) * self.packet_loss
    }

    /// Can a UAV at `p` hear the ground station?
    pub fn station_reaches(&self, p: [f64; 2]) -> bool {
        let (dx, dy) = (p[0] - self.station[0], p[1] - self.station[1]);
        (dx * dx + dy * dy).sqrt() <= self.station_range_m
    }
}

/// Charging pads, where a UAV's battery is swapped (DESIGN.md §3, dynamic capability).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChargingParams {
    /// Pad positions (m). Empty: four pads at the free points nearest the quadrants' centres.
    pub pads: Vec<[f64; 2]>,
    /// A UAV within this distance of a pad, slower than the hover speed, is on it (m).
    pub pad_radius_m: f64,
    /// Time a battery swap takes (s); the UAV leaves with a full battery.
    pub swap_s: f64,
    /// Share of the capacity a UAV keeps in reserve when it decides whether it can serve a
    /// task and still reach a pad.
    pub reserve: f64,
}

impl Default for ChargingParams {
    fn default() -> Self {
        Self { pads: Vec::new(), pad_radius_m: 5.0, swap_s: 20.0, reserve: 0.1 }
    }
}

/// Most charging pads a scenario may list.
pub const MAX_PADS: usize = 256;
/// Most vehicles a scenario may spawn (`[traffic] vehicles`).
pub const MAX_VEHICLES: usize = 20_000;
/// Most pedestrians a scenario may spawn (`[traffic] pedestrians`).
pub const MAX_PEDESTRIANS: usize = 100_000;

/// How the world waits for its agents in process mode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LockstepParams {
    /// Wall-clock wait for all live agents' commands per tick before the late ones are
    /// counted as missing (ms).
    pub deadline_ms: f64,
    /// A UAV whose agent sent nothing keeps its last command this many ticks, then hovers.
    pub hold_ticks: u32,
    /// After this many ticks without a command the UAV is marked lost.
    pub lost_after_ticks: u32,
}

impl Default for LockstepParams {
    fn default() -> Self {
        Self { deadline_ms: 2000.0, hold_ticks: 5, lost_after_ticks: 20 }
    }
}

/// Task types in scenario files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskType {
    Patrol,
    Tracking,
    Inspection,
}

impl TaskType {
    /// The wire code of [`ipc_types::task_kind`].
    pub fn code(self) -> u8 {
        match self {
            TaskType::Patrol => ipc_types::task_kind::PATROL,
            TaskType::Tracking => ipc_types::task_kind::TRACKING,
            TaskType::Inspection => ipc_types::task_kind::INSPECTION,
        }
    }

    /// The name used in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            TaskType::Patrol => "patrol",
            TaskType::Tracking => "tracking",
            TaskType::Inspection => "inspection",
        }
    }
}

/// Target classes in scenario files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    Area,
    Point,
    Pedestrian,
    Crowd,
    Vehicle,
    TrafficLight,
}

impl Target {
    /// The wire code of [`ipc_types::target_class`].
    pub fn code(self) -> u8 {
        use ipc_types::target_class as t;
        match self {
            Target::Area => t::AREA,
            Target::Point => t::POINT,
            Target::Pedestrian => t::PEDESTRIAN,
            Target::Crowd => t::CROWD,
            Target::Vehicle => t::VEHICLE,
            Target::TrafficLight => t::TRAFFIC_LIGHT,
        }
    }

    /// The name used in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Target::Area => "area",
            Target::Point => "point",
            Target::Pedestrian => "pedestrian",
            Target::Crowd => "crowd",
            Target::Vehicle => "vehicle",
            Target::TrafficLight => "traffic_light",
        }
    }
}

/// A structured task `(x, y, weight, type)` with its target class and extent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    #[serde(rename = "type")]
    pub kind: TaskType,
    pub target: Target,
    pub x: f64,
    pub y: f64,
    pub radius: f64,
    pub weight: f64,
    /// Time from release to deadline (s); absent = the scenario's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline_s: Option<f64>,
    /// Service needed (s); absent = the scenario's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub service_s: Option<f64>,
    /// The free point the UAVs serve the task from when `(x, y)` lies inside a building
    /// (the semantic parser sets it); absent = `(x, y)`. `x, y` stay as the user gave them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub service: Option<[f64; 2]>,
}

impl TaskSpec {
    /// The point the task is served from: [`TaskSpec::service`], else `(x, y)`.
    pub fn service_point(&self) -> [f64; 2] {
        self.service.unwrap_or([self.x, self.y])
    }
}

/// A timed instruction: its text, and (until the semantic parser is wired in, or to pin a
/// parse) the tasks it stands for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Instruction {
    /// Sim time of the first release (s).
    pub at_s: f64,
    pub text: String,
    /// Re-issue every this many seconds (standing orders such as patrols).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repeat_every_s: Option<f64>,
    /// Deadline (s after release) of the tasks the parser reads from `text`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline_s: Option<f64>,
    /// Service time (s) of the tasks the parser reads from `text`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub service_s: Option<f64>,
    #[serde(default)]
    pub tasks: Vec<TaskSpec>,
}

/// A scenario that could not be used. Each message is one line.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The text is longer than [`MAX_SCENARIO_BYTES`].
    #[error("the scenario is {0} bytes, more than the limit of {MAX_SCENARIO_BYTES}")]
    TooLarge(usize),
    /// The text is not valid TOML or does not fit the schema (an unknown key, a value of the
    /// wrong type): where, what, and the start of the offending line.
    #[error("line {line}, column {column}: {message}{}", .snippet.as_ref().map(|s| format!(" (at `{s}`)")).unwrap_or_default())]
    Syntax { line: usize, column: usize, message: String, snippet: Option<String> },
    /// A value is out of its allowed range (`line`: of the value, when the text is known).
    #[error("key `{key}`{}: {reason}", .line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Invalid { key: KeyPath, line: Option<usize>, reason: String },
}

/// A number as a message shows it: plainly in the usual range (`25`, `0.15`), in exponent
/// form beyond it (`1e308`, `1e-9`), so that an absurd value cannot fill a message with
/// hundreds of digits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        if v == 0.0 || !v.is_finite() || (1e-4..1e15).contains(&v.abs()) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

/// Where a value sits in the scenario: `fleet[1].max_speed`, `traffic.green_s`,
/// `instruction[3].tasks[0].weight`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct KeyPath(Vec<Seg>);

/// One step of a [`KeyPath`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Seg {
    Key(String),
    Index(usize),
}

impl KeyPath {
    /// The steps.
    pub fn segments(&self) -> &[Seg] {
        &self.0
    }

    /// The index `i` of `instruction[i]` when the path lies in an instruction.
    pub fn instruction_index(&self) -> Option<usize> {
        match self.0.as_slice() {
            [Seg::Key(k), Seg::Index(i), ..] if k == "instruction" => Some(*i),
            _ => None,
        }
    }

    /// The same path under `instruction[i]` replaced by nothing: the key inside the
    /// instruction (`tasks[0].weight`), for messages that name the instruction another way.
    pub fn within_instruction(&self) -> KeyPath {
        match self.instruction_index() {
            Some(_) => KeyPath(self.0[2..].to_vec()),
            None => self.clone(),
        }
    }

    /// The 1-based line of the deepest value of this path that `text` has.
    pub fn line_in(&self, text: &str) -> Option<usize> {
        let doc = toml::de::DeTable::parse(text).ok()?;
        let mut span = None;
        let mut at: Option<&toml::Spanned<toml::de::DeValue<'_>>> = None;
        for seg in &self.0 {
            let next = match (seg, at) {
                (Seg::Key(k), None) => doc.get_ref().get(k.as_str()),
                (Seg::Key(k), Some(v)) => v.get_ref().get(k.as_str()),
                (Seg::Index(i), Some(v)) => v.get_ref().get(*i),
                (Seg::Index(_), None) => None,
            };
            let Some(v) = next else { break };
            span = Some(v.span());
            at = Some(v);
        }
        span.map(|s| line_of_offset(text, s.start))
    }
}

impl std::fmt::Display for KeyPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, seg) in self.0.iter().enumerate() {
            match seg {
                Seg::Key(k) if i == 0 => write!(f, "{k}")?,
                Seg::Key(k) => write!(f, ".{k}")?,
                Seg::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// The 1-based line of byte `offset` of `text`.
fn line_of_offset(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())].iter().filter(|b| **b == b'\n').count() + 1
}

impl ScenarioError {
    /// A TOML or schema error of `text` as one line ([`ScenarioError::Syntax`]).
    fn syntax(text: &str, e: &toml::de::Error) -> Self {
        let start = e.span().map_or(0, |s| s.start).min(text.len());
        let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
        let column = text[line_start..start].chars().count() + 1;
        let snippet = text[line_start..].lines().next().map(str::trim).filter(|l| !l.is_empty()).map(|l| {
            let cut: String = l.chars().take(60).collect();
            if cut.len() < l.len() { format!("{cut}…") } else { cut }
        });
        let message = e.message().lines().next().unwrap_or("invalid TOML").trim().to_owned();
        ScenarioError::Syntax { line: line_of_offset(text, start), column, message, snippet }
    }
}

/// Range checks of [`Scenario::validate`]: each names the path of a bad value
/// ([`KeyPath`]; [`Scenario::parse`] adds the line).
#[derive(Clone, Debug, Default)]
struct Checker {
    at: KeyPath,
}

impl Checker {
    /// The checks of the table `key` inside this one (`traffic`, `tasks`).
    fn within(&self, key: &str) -> Checker {
        let mut at = self.at.clone();
        at.0.push(Seg::Key(key.to_owned()));
        Checker { at }
    }

    /// The checks of entry `i` of the array `key` (`fleet`, `instruction`, `tasks`).
    fn item(&self, key: &str, i: usize) -> Checker {
        let mut at = self.within(key).at;
        at.0.push(Seg::Index(i));
        Checker { at }
    }

    /// The error for `key`.
    fn bad(&self, key: &str, reason: String) -> Result<(), ScenarioError> {
        Err(ScenarioError::Invalid { key: self.within(key).at, line: None, reason })
    }

    fn positive(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            self.bad(key, format!("must be a positive number, got {}", Num(v)))
        }
    }

    fn non_negative(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            self.bad(key, format!("must be a non-negative number, got {}", Num(v)))
        }
    }

    fn unit(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        self.range(key, v, 0.0, 1.0)
    }

    /// A finite number within `[lo, hi]`.
    fn range(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<(), ScenarioError> {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(())
        } else {
            self.bad(key, format!("must be within [{}, {}], got {}", Num(lo), Num(hi), Num(v)))
        }
    }

    /// A weight in (0, 1].
    fn weight(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if v > 0.0 && v <= 1.0 { Ok(()) } else { self.bad(key, format!("must be within (0, 1], got {}", Num(v))) }
    }

    /// A count in `lo..=hi`.
    fn count(&self, key: &str, v: u32, lo: u32, hi: u32) -> Result<(), ScenarioError> {
        if (lo..=hi).contains(&v) { Ok(()) } else { self.bad(key, format!("must be within {lo}..={hi}, got {v}")) }
    }
}

/// Most ants, wolves, whales or iterations of one metaheuristic search.
pub const MAX_SEARCH_SIZE: u32 = 1000;

/// Most items in one CBBA bundle (the bundle and the winning bids share a state's claims).
pub const MAX_BUNDLE_LEN: u32 = 16;

impl Scenario {
    /// The built-in default.
    pub fn builtin() -> Self {
        // The default file is tested by `the_builtin_scenario_parses_and_validates`.
        match Self::parse(DEFAULT_SCENARIO) {
            Ok(s) => s,
            Err(e) => panic!("the built-in scenario is broken: {e}"),
        }
    }

    /// Parse and validate a scenario from TOML text.
    pub fn parse(text: &str) -> Result<Self, ScenarioError> {
        if text.len() > MAX_SCENARIO_BYTES {
            return Err(ScenarioError::TooLarge(text.len()));
        }
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::syntax(text, &e))?;
        scenario.validate(Some(text))?;
        Ok(scenario)
    }

    /// Serialise back to TOML (the resolved scenario every process of a run reads).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Number of UAVs in the fleet.
    pub fn n_uavs(&self) -> usize {
        self.fleet.iter().map(|f| f.count).sum()
    }

    /// Number of ticks in the episode.
    pub fn n_ticks(&self) -> u64 {
        (self.duration_s / self.tick_s).round().max(0.0) as u64
    }

    /// Rescale the fleet to `n` UAVs, keeping the types' shares (at least one of each type
    /// that had any, when `n` allows).
    pub fn set_uavs(&mut self, n: usize) {
        let total = self.n_uavs().max(1);
        let mut assigned = 0;
        let len = self.fleet.len();
        for (i, f) in self.fleet.iter_mut().enumerate() {
            let c = if i + 1 == len { n.saturating_sub(assigned) } else { (f.count * n + total / 2) / total };
            f.count = c;
            assigned += c;
        }
    }

    /// Fleet entry of each UAV id, in id order.
    pub fn uav_types(&self) -> Vec<&FleetEntry> {
        self.fleet.iter().flat_map(|f| std::iter::repeat_n(f, f.count)).collect()
    }

    /// The radio, the batteries and the charging pads.
    fn validate_radio_and_energy(&self, root: &Checker) -> Result<(), ScenarioError> {
        let (r, check) = (&self.radio, root.within("radio"));
        check.positive("comm_radius_m", r.comm_radius_m)?;
        check.unit("packet_loss", r.packet_loss)?;
        check.unit("burst_enter", r.burst_enter)?;
        check.unit("burst_exit", r.burst_exit)?;
        check.unit("burst_loss", r.burst_loss)?;
        if r.burst_enter > 0.0 && r.burst_exit <= 0.0 {
            return check.bad("burst_exit", "must be above 0 when burst_enter is (a fade would never end)".to_owned());
        }
        for (key, v) in [
            ("latency_ticks", r.latency_ticks),
            ("assignment_latency_ticks", r.assignment_latency_ticks),
            ("uplink_latency_ticks", r.uplink_latency_ticks),
        ] {
            if v > MAX_LATENCY_TICKS {
                return check.bad(key, format!("must be at most {MAX_LATENCY_TICKS} ticks, got {v}"));
            }
        }
        if !r.station.iter().all(|v| v.is_finite()) {
            return check
                .bad("station", format!("must be a finite point, got [{}, {}]", Num(r.station[0]), Num(r.station[1])));
        }
        check.non_negative("station_range_m", r.station_range_m)?;
        for (i, f) in self.fleet.iter().enumerate() {
            let check = root.item("fleet", i);
            check.non_negative("battery_kj", f.battery_kj)?;
            check.non_negative("drain_j_per_m", f.drain_j_per_m)?;
            check.non_negative("hover_w", f.hover_w)?;
            check.range("start_charge_min", f.start_charge_min, 0.05, 1.0)?;
            if f.has_battery() && f.energy_j(1.0, 1.0) <= 0.0 {
                return check.bad("battery_kj", "a battery needs drain_j_per_m or hover_w above 0".into());
            }
        }
        let (c, check) = (&self.charging, root.within("charging"));
        if c.pads.len() > MAX_PADS {
            return check.bad("pads", format!("must be at most {MAX_PADS} pads, got {}", c.pads.len()));
        }
        for (i, p) in c.pads.iter().enumerate() {
            if !p.iter().all(|v| v.is_finite() && (0.0..=self.city.size_m).contains(v)) {
                return check.bad(
                    "pads",
                    format!(
                        "pad {i} at [{}, {}] is not on the map (0..{} m)",
                        Num(p[0]),
                        Num(p[1]),
                        Num(self.city.size_m)
                    ),
                );
            }
        }
        check.positive("pad_radius_m", c.pad_radius_m)?;
        check.positive("swap_s", c.swap_s)?;
        if !(0.0..0.9).contains(&c.reserve) {
            return check.bad("reserve", format!("must be within [0, 0.9), got {}", Num(c.reserve)));
        }
        root.within("tasks").positive("target_report_s", self.tasks.target_report_s)
    }

    /// Check ranges. `source` (the text) is used to name the line of a bad value.
    pub fn validate(&self, source: Option<&str>) -> Result<(), ScenarioError> {
        let check = Checker::default();
        let checked = self
            .validate_run(&check)
            .and_then(|()| self.validate_radio_and_energy(&check))
            .and_then(|()| self.validate_city_and_traffic(&check))
            .and_then(|()| self.validate_fleet(&check))
            .and_then(|()| self.validate_field(&check))
            .and_then(|()| self.validate_tasks_and_events(&check))
            .and_then(|()| self.validate_instructions(&check));
        match (checked, source) {
            (Err(ScenarioError::Invalid { key, line: None, reason }), Some(text)) => {
                Err(ScenarioError::Invalid { line: key.line_in(text), key, reason })
            }
            (other, _) => other,
        }
    }

    /// The episode and its name.
    fn validate_run(&self, check: &Checker) -> Result<(), ScenarioError> {
        let chars = self.name.chars().count();
        if chars > MAX_NAME_CHARS {
            return check.bad("name", format!("is {chars} characters long, more than the limit of {MAX_NAME_CHARS}"));
        }
        if self.name.chars().any(char::is_control) {
            // It is printed in reports and chart titles: no terminal escape, no line break.
            return check.bad("name", "must not contain control characters (escapes, line breaks, tabs)".into());
        }
        check.positive("duration_s", self.duration_s)?;
        check.positive("tick_s", self.tick_s)?;
        if self.tick_s > 1.0 {
            return check.bad("tick_s", format!("must be at most 1 s, got {}", Num(self.tick_s)));
        }
        if self.duration_s / self.tick_s > 10_000_000.0 {
            return check.bad("duration_s", "more than ten million ticks".into());
        }
        if self.n_ticks() == 0 {
            return check.bad(
                "duration_s",
                format!(
                    "{} s is not one tick of {} s: the episode would not run",
                    Num(self.duration_s),
                    Num(self.tick_s)
                ),
            );
        }
        Ok(())
    }

    /// The city and the traffic: finite, and within the ranges [`CityParams::sanitized`] and
    /// [`TrafficParams::sanitized`] would otherwise clamp them to without a word.
    fn validate_city_and_traffic(&self, check: &Checker) -> Result<(), ScenarioError> {
        let (c, city) = (&self.city, check.within("city"));
        city.range("size_m", c.size_m, 100.0, 10_000.0)?;
        city.range("street_spacing_m", c.street_spacing_m, 20.0, c.size_m / 2.0)?;
        city.range("road_width_m", c.road_width_m, 4.0, 0.8 * c.street_spacing_m)?;
        city.unit("park_fraction", c.park_fraction)?;
        city.range("grid_cell_m", c.grid_cell_m, (c.size_m / 2000.0).max(1.0), c.street_spacing_m)?;
        let (t, traffic) = (&self.traffic, check.within("traffic"));
        for (k, v, hi) in [("vehicles", t.vehicles, MAX_VEHICLES), ("pedestrians", t.pedestrians, MAX_PEDESTRIANS)] {
            if v > hi {
                return traffic.bad(k, format!("must be at most {hi}, got {v}"));
            }
        }
        traffic.range("green_s", t.green_s, 1.0, 600.0)?;
        traffic.range("yellow_s", t.yellow_s, 0.0, 60.0)?;
        traffic.range("all_red_s", t.all_red_s, 0.0, 60.0)?;
        traffic.range("vehicle_speed", t.vehicle_speed, 0.5, 40.0)?;
        traffic.range("pedestrian_speed", t.pedestrian_speed, 0.1, 5.0)
    }

    /// The fleet's size and every type's limits and capabilities.
    fn validate_fleet(&self, check: &Checker) -> Result<(), ScenarioError> {
        if self.fleet.is_empty() {
            return check.bad("fleet", "the fleet has no entries".into());
        }
        let n = self.n_uavs();
        if n == 0 || n > ipc_types::MAX_UAVS {
            return check.bad("count", format!("the fleet must have 1 to {} UAVs, has {n}", ipc_types::MAX_UAVS));
        }
        for (i, f) in self.fleet.iter().enumerate() {
            let check = check.item("fleet", i);
            check.positive("max_speed", f.max_speed)?;
            check.positive("max_accel", f.max_accel)?;
            check.positive("sensing_radius", f.sensing_radius)?;
            for (k, v) in [
                ("patrol", f.capability.patrol),
                ("tracking", f.capability.tracking),
                ("inspection", f.capability.inspection),
            ] {
                check.within("capability").unit(k, v)?;
            }
        }
        Ok(())
    }

    /// The coordination field's parameters.
    fn validate_field(&self, check: &Checker) -> Result<(), ScenarioError> {
        let fp = &self.field;
        let check = &check.within("field");
        for (k, v) in [
            ("sigma", fp.sigma),
            ("r0", fp.r0),
            ("density_h", fp.density_h),
            ("slow_radius", fp.slow_radius),
            ("idle_spread_m", fp.idle_spread_m),
            ("patrol_cell_weight", fp.patrol_cell_weight),
        ] {
            check.positive(k, v)?;
        }
        check.non_negative("separation_m", fp.separation_m)?;
        check.non_negative("commit_margin", fp.commit_margin)?;
        check.range("tail_s", fp.tail_s, 0.0, 86_400.0)?;
        check.range("horizon_m", fp.horizon_m, 0.0, 100_000.0)?;
        check.range("scarcity_s", fp.scarcity_s, 1e-3, 86_400.0)?;
        for (k, v) in [
            ("k", fp.k),
            ("nu", fp.nu),
            ("kappa", fp.kappa),
            ("gamma_gain", fp.gamma_gain),
            ("sigma_diffusion", fp.sigma_diffusion),
        ] {
            check.non_negative(k, v)?;
        }
        if fp.replan_ticks == 0 {
            return check.bad("replan_ticks", "must be at least 1".into());
        }
        Ok(())
    }

    /// The task parameters, the emergent events, the lockstep deadline and the planner.
    fn validate_tasks_and_events(&self, root: &Checker) -> Result<(), ScenarioError> {
        let tp = &self.tasks;
        let check = &root.within("tasks");
        for (k, v) in [
            ("deadline_s", tp.deadline_s),
            ("inspection_dwell_s", tp.inspection_dwell_s),
            ("inspection_radius", tp.inspection_radius),
            ("tracking_time_s", tp.tracking_time_s),
            ("max_urgency_factor", tp.max_urgency_factor),
            ("hover_speed", tp.hover_speed),
        ] {
            check.positive(k, v)?;
        }
        check.unit("patrol_coverage", tp.patrol_coverage)?;
        check.unit("consumed_share", tp.consumed_share)?;
        check.non_negative("aging_per_s", tp.aging_per_s)?;
        let ev = &self.events;
        let check = &root.within("events");
        for (k, v) in [
            ("crowd_per_min", ev.crowd_per_min),
            ("incident_per_min", ev.incident_per_min),
            ("signal_fault_per_min", ev.signal_fault_per_min),
            ("suspect_per_min", ev.suspect_per_min),
        ] {
            if !(v.is_finite() && (0.0..=600.0).contains(&v)) {
                return check.bad(k, format!("must be within [0, 600] per minute, got {}", Num(v)));
            }
        }
        check.weight("weight", ev.weight)?;
        let deadline = self.lockstep.deadline_ms;
        if !(deadline.is_finite() && deadline > 0.0 && deadline <= MAX_DEADLINE_MS) {
            // Beyond it the wait is no deadline (and 1e308 ms is not even a Duration).
            return root
                .within("lockstep")
                .bad("deadline_ms", format!("must be within (0, {}] ms, got {}", Num(MAX_DEADLINE_MS), Num(deadline)));
        }
        let check = &root.within("planner");
        check.positive("replan_s", self.planner.replan_s)?;
        check.positive("horizon_s", self.planner.horizon_s)?;
        check.range("telemetry_horizon_s", self.planner.telemetry_horizon_s, 0.0, 86_400.0)?;
        if let Some(k) = self.planner.kill_at_s {
            check.non_negative("kill_at_s", k)?;
        }
        self.validate_allocators(root)
    }

    /// The allocators' tunable parameters: `[planner]` (hysteresis, the metaheuristics),
    /// `[cbba]`, `[lloyd]`. The limits are what the code can run, wider than the tuning
    /// ranges of `docs/guide/allocators.md`.
    fn validate_allocators(&self, root: &Checker) -> Result<(), ScenarioError> {
        let check = &root.within("planner");
        let p = &self.planner;
        check.range("keep_s", p.keep_s, 0.0, 3600.0)?;
        for (k, v) in [
            ("aco_ants", p.aco_ants),
            ("aco_iterations", p.aco_iterations),
            ("gwo_wolves", p.gwo_wolves),
            ("gwo_iterations", p.gwo_iterations),
            ("woa_whales", p.woa_whales),
            ("woa_iterations", p.woa_iterations),
        ] {
            check.count(k, v, 1, MAX_SEARCH_SIZE)?;
        }
        check.range("aco_alpha", p.aco_alpha, 0.0, 10.0)?;
        check.range("aco_beta", p.aco_beta, 0.0, 10.0)?;
        check.weight("aco_rho", p.aco_rho)?;
        let check = &root.within("cbba");
        check.count("bundle_len", self.cbba.bundle_len, 1, MAX_BUNDLE_LEN)?;
        check.weight("discount_per_s", self.cbba.discount_per_s)?;
        let check = &root.within("lloyd");
        let l = &self.lloyd;
        if !(l.reach_share > 0.0 && l.reach_share <= 10.0) {
            return check.bad("reach_share", format!("must be within (0, 10], got {}", Num(l.reach_share)));
        }
        if !(l.point_sigma_m > 0.0 && l.point_sigma_m <= 10_000.0) {
            return check.bad("point_sigma_m", format!("must be within (0, 10000] m, got {}", Num(l.point_sigma_m)));
        }
        Ok(())
    }

    /// The timed instructions and the tasks pinned to them (on the map, at most
    /// `MAX_SPECS` in all).
    fn validate_instructions(&self, root: &Checker) -> Result<(), ScenarioError> {
        let size = self.city.size_m;
        let mut specs = 0usize;
        for (i, ins) in self.instructions.iter().enumerate() {
            let check = root.item("instruction", i);
            if ins.text.len() > MAX_INSTRUCTION_BYTES {
                return check.bad(
                    "text",
                    format!("is {} bytes long, more than the limit of {MAX_INSTRUCTION_BYTES}", ins.text.len()),
                );
            }
            if !(ins.at_s.is_finite() && ins.at_s >= 0.0) {
                return check.bad("at_s", format!("must be a non-negative time, got {}", Num(ins.at_s)));
            }
            if let Some(r) = ins.repeat_every_s
                && !(r.is_finite() && r >= 1.0)
            {
                return check.bad("repeat_every_s", format!("must be at least 1 s, got {}", Num(r)));
            }
            for (j, t) in ins.tasks.iter().enumerate() {
                specs += 1;
                let check = check.item("tasks", j);
                for (k, v) in [("x", t.x), ("y", t.y)] {
                    if !(v.is_finite() && (0.0..=size).contains(&v)) {
                        return check
                            .bad(k, format!("task ({}, {}) lies outside the {} m map", Num(t.x), Num(t.y), Num(size)));
                    }
                }
                if t.kind == TaskType::Patrol && t.target != Target::Area {
                    return check.bad(
                        "target",
                        format!(
                            "a patrol task sweeps an area: its target must be \"area\", got \"{}\"",
                            t.target.name()
                        ),
                    );
                }
                if let Some([sx, sy]) = t.service
                    && !(sx.is_finite() && sy.is_finite() && (0.0..=size).contains(&sx) && (0.0..=size).contains(&sy))
                {
                    return check.bad(
                        "service",
                        format!("service point ({sx}, {sy}) of \"{}\" lies outside the {size} m map", ins.text),
                    );
                }
                check.positive("radius", t.radius)?;
                check.weight("weight", t.weight)?;
                if let Some(d) = t.deadline_s {
                    check.positive("deadline_s", d)?;
                }
                if let Some(d) = t.service_s {
                    check.positive("service_s", d)?;
                }
            }
        }
        if specs > ipc_types::MAX_SPECS {
            return root.bad("instruction", format!("at most {} tasks in all, got {specs}", ipc_types::MAX_SPECS));
        }
        Ok(())
    }

    /// Every task release of the episode in time order: (release time, instruction index,
    /// spec), standing orders expanded.
    pub fn releases(&self) -> Vec<(f64, u32, TaskSpec)> {
        let mut out = Vec::new();
        for (i, ins) in self.instructions.iter().enumerate() {
            let mut t = ins.at_s;
            loop {
                if t >= self.duration_s {
                    break;
                }
                for spec in &ins.tasks {
                    out.push((t, i as u32, *spec));
                }
                match ins.repeat_every_s {
                    Some(r) if r >= 1.0 => t += r,
                    _ => break,
                }
                if out.len() >= ipc_types::MAX_SPECS {
                    break;
                }
            }
        }
        out.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        out.truncate(ipc_types::MAX_SPECS);
        out
    }
}

/// Traffic parameters; [`TrafficParams::sanitized`] clamps silly values.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TrafficParams {
    /// Number of vehicles to spawn (default 120; at most [`MAX_VEHICLES`], fewer if lanes are full).
    pub vehicles: usize,
    /// Number of pedestrians to spawn (default 400; at most 20000).
    pub pedestrians: usize,
    /// Green time per axis (s, default 25; 1..=600).
    pub green_s: f64,
    /// Yellow time per axis (s, default 3; 0..=60).
    pub yellow_s: f64,
    /// All-red clearance after each yellow (s, default 2; 0..=60).
    pub all_red_s: f64,
    /// Cruise speed limit of vehicles (m/s, default 10; 0.5..=40).
    pub vehicle_speed: f64,
    /// Mean walking speed (m/s, default 1.4; 0.1..=5).
    pub pedestrian_speed: f64,
}

impl Default for TrafficParams {
    fn default() -> Self {
        TrafficParams {
            vehicles: 120,
            pedestrians: 400,
            green_s: 25.0,
            yellow_s: 3.0,
            all_red_s: 2.0,
            vehicle_speed: 10.0,
            pedestrian_speed: 1.4,
        }
    }
}

impl TrafficParams {
    /// A copy with every field clamped to a sane range (non-finite values take defaults).
    pub fn sanitized(&self) -> TrafficParams {
        let d = TrafficParams::default();
        let f = |v: f64, def: f64, lo: f64, hi: f64| if v.is_finite() { v.clamp(lo, hi) } else { def };
        TrafficParams {
            vehicles: self.vehicles.min(MAX_VEHICLES),
            pedestrians: self.pedestrians.min(20_000),
            green_s: f(self.green_s, d.green_s, 1.0, 600.0),
            yellow_s: f(self.yellow_s, d.yellow_s, 0.0, 60.0),
            all_red_s: f(self.all_red_s, d.all_red_s, 0.0, 60.0),
            vehicle_speed: f(self.vehicle_speed, d.vehicle_speed, 0.5, 40.0),
            pedestrian_speed: f(self.pedestrian_speed, d.pedestrian_speed, 0.1, 5.0),
        }
    }

    /// Length of one full signal cycle (s): both axes' green + yellow + all-red.
    pub fn cycle_s(&self) -> f64 {
        let p = self.sanitized();
        2.0 * (p.green_s + p.yellow_s + p.all_red_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_scenario_parses_and_validates() {
        let sut = Scenario::parse(DEFAULT_SCENARIO).expect("default scenario");
        assert_eq!(sut.n_uavs(), 20);
        assert!(sut.instructions.len() >= 10);
        // Its instructions are text for the semantic parser; none pins its tasks.
        assert!(sut.instructions.iter().all(|i| !i.text.is_empty() && i.tasks.is_empty()));
        assert!(sut.instructions.iter().any(|i| i.repeat_every_s.is_some()));
    }

    #[test]
    fn the_allocators_parameters_parse_as_scenario_keys_with_todays_defaults() {
        let sut = Scenario::builtin();
        assert_eq!(sut.planner, PlannerParams::default());
        assert_eq!((sut.planner.keep_s, sut.planner.aco_ants, sut.planner.gwo_iterations), (15.0, 20, 40));
        assert_eq!((sut.cbba.bundle_len, sut.cbba.discount_per_s), (3, 0.98));
        assert_eq!(sut.lloyd.reach_m(400.0), 160.0);
        let text = format!(
            "{DEFAULT_SCENARIO}\n[planner]\nkeep_s = 30.0\naco_ants = 7\naco_iterations = 9\naco_alpha = 1.5\n\
             aco_beta = 3.0\naco_rho = 0.2\ngwo_wolves = 11\ngwo_iterations = 12\nwoa_whales = 13\n\
             woa_iterations = 14\n[cbba]\nbundle_len = 5\ndiscount_per_s = 0.95\n[lloyd]\nreach_share = 0.1\n\
             point_sigma_m = 80.0\n"
        );
        let sut = Scenario::parse(&text).expect("tuned keys");
        let p = sut.planner;
        assert_eq!(
            (p.keep_s, p.aco_ants, p.aco_iterations, p.aco_alpha, p.aco_beta, p.aco_rho),
            (30.0, 7, 9, 1.5, 3.0, 0.2)
        );
        assert_eq!((p.gwo_wolves, p.gwo_iterations, p.woa_whales, p.woa_iterations), (11, 12, 13, 14));
        assert_eq!(sut.cbba, CbbaParams { bundle_len: 5, discount_per_s: 0.95 });
        assert_eq!(sut.lloyd, LloydParams { reach_share: 0.1, point_sigma_m: 80.0 });
        // The reach keeps today's clamp.
        assert_eq!(sut.lloyd.reach_m(400.0), 50.0);
        assert_eq!(Scenario::parse(&sut.to_toml()).expect("round trip"), sut);
    }

    #[test]
    fn an_allocator_parameter_out_of_its_range_is_refused_with_its_key() {
        for (section, line, key) in [
            ("planner", "keep_s = -1.0", "keep_s"),
            ("planner", "aco_ants = 0", "aco_ants"),
            ("planner", "aco_iterations = 100000", "aco_iterations"),
            ("planner", "aco_alpha = 11.0", "aco_alpha"),
            ("planner", "aco_beta = -0.5", "aco_beta"),
            ("planner", "aco_rho = 0.0", "aco_rho"),
            ("planner", "gwo_wolves = 0", "gwo_wolves"),
            ("planner", "gwo_iterations = 0", "gwo_iterations"),
            ("planner", "woa_whales = 1001", "woa_whales"),
            ("planner", "woa_iterations = 0", "woa_iterations"),
            ("cbba", "bundle_len = 0", "bundle_len"),
            ("cbba", "bundle_len = 17", "bundle_len"),
            ("cbba", "discount_per_s = 1.5", "discount_per_s"),
            ("cbba", "discount_per_s = 0.0", "discount_per_s"),
            ("lloyd", "reach_share = 0.0", "reach_share"),
            ("lloyd", "point_sigma_m = -3.0", "point_sigma_m"),
        ] {
            let text = format!("{DEFAULT_SCENARIO}\n[{section}]\n{line}\n");
            let err = Scenario::parse(&text).expect_err(line).to_string();
            assert!(err.contains(&format!("`{section}.{key}`")) && err.contains("must be within"), "{line}: {err}");
            assert!(err.contains("line"), "{line}: {err}");
        }
        let gone = format!("{DEFAULT_SCENARIO}\n[planner]\npatrol_max_uavs = 3\n");
        assert!(Scenario::parse(&gone).is_err(), "the old capacity keys are gone");
    }

    #[test]
    fn a_bad_value_is_reported_with_its_key_and_line() {
        let text = DEFAULT_SCENARIO.replace("tick_s = 0.1", "tick_s = -1.0");
        let err = Scenario::parse(&text).expect_err("negative tick").to_string();
        assert!(err.contains("tick_s"), "{err}");
        assert!(err.contains("line"), "{err}");
    }

    #[test]
    fn an_unknown_key_is_reported_with_its_line() {
        let text = format!("{DEFAULT_SCENARIO}\n[field]\nbogus = 3\n");
        let err = Scenario::parse(&text).expect_err("unknown key").to_string();
        assert!(err.contains("line"), "{err}");
    }

    #[test]
    fn a_task_outside_the_map_is_rejected() {
        let text = format!(
            "{DEFAULT_SCENARIO}\n[[instruction]]\nat_s = 1.0\ntext = \"inspect far away\"\ntasks = [{{ type = \"inspection\", target = \"point\", x = 5000.0, y = 10.0, radius = 20.0, weight = 0.5 }}]\n"
        );
        let err = Scenario::parse(&text).expect_err("outside").to_string();
        assert!(err.contains("outside"), "{err}");
    }

    #[test]
    fn the_fleet_rescales_keeping_both_types() {
        let mut sut = Scenario::builtin();
        sut.set_uavs(8);
        assert_eq!(sut.n_uavs(), 8);
        assert!(sut.fleet.iter().all(|f| f.count == 4));
        sut.set_uavs(101);
        assert_eq!(sut.n_uavs(), 101);
    }

    #[test]
    fn the_resolved_scenario_round_trips_through_toml() {
        let sut = Scenario::builtin();
        let back = Scenario::parse(&sut.to_toml()).expect("round trip");
        assert_eq!(sut, back);
    }
}
