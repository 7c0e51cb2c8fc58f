//! What a bench runs: the algorithms, CoordField's ablation variants (one term of the field
//! switched off), the radio cases (`--radio`: CoordField and Hungarian when the radio or the
//! planner fails), and `--algorithms all|a,b,...` parsed through the same names.

use anyhow::Result;
use citymap::scenario::{Algorithm, Scenario};

use crate::args::AlgorithmArg;
use crate::output::bad;

/// A term of the coordination field that the ablation switches off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ablation {
    Vortex,
    Pressure,
    Viscosity,
    TypeMatching,
    Workload,
    /// Issue 23: the claims' fixed age of 10 ticks instead of their links' delay.
    ClaimTiming,
    /// Issue 23: no dead reckoning of neighbours for separation.
    DeadReckoning,
    /// Issue 23: an area's urgency not shared over its open cells.
    FinishAreas,
    /// Issue 23: the Gaussian to the end (`tail_s = 0`).
    Tail,
    /// Issue 23: no scarcity rules.
    Scarcity,
}

impl Ablation {
    /// Every ablation, in report order.
    pub const ALL: [Ablation; 10] = [
        Ablation::Vortex,
        Ablation::Pressure,
        Ablation::Viscosity,
        Ablation::TypeMatching,
        Ablation::Workload,
        Ablation::ClaimTiming,
        Ablation::DeadReckoning,
        Ablation::FinishAreas,
        Ablation::Tail,
        Ablation::Scarcity,
    ];

    /// The variant's name: `coordfield-no-<term>`.
    pub fn variant_name(self) -> &'static str {
        match self {
            Ablation::Vortex => "coordfield-no-vortex",
            Ablation::Pressure => "coordfield-no-pressure",
            Ablation::Viscosity => "coordfield-no-viscosity",
            Ablation::TypeMatching => "coordfield-no-type-matching",
            Ablation::Workload => "coordfield-no-workload",
            Ablation::ClaimTiming => "coordfield-no-claim-timing",
            Ablation::DeadReckoning => "coordfield-no-dead-reckoning",
            Ablation::FinishAreas => "coordfield-no-finish-areas",
            Ablation::Tail => "coordfield-no-tail",
            Ablation::Scarcity => "coordfield-no-scarcity",
        }
    }
}

/// A condition of the radio or of the planner that `--radio` runs every algorithm under: a
/// point of the latency × loss grid, a bursty (Gilbert–Elliott) radio, the station in a
/// corner, the planner killed. A link latency applies to the neighbour states and to the
/// ground station's assignments alike, and so does a loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RadioCase {
    /// Latency (ticks) and i.i.d. loss (per mille).
    Link { latency: u32, loss_permille: u16 },
    /// Latency (ticks) over the bursty radio [`BURSTY`].
    Bursty { latency: u32 },
    /// The ground station in the south-west corner, reaching 600 m.
    StationCorner600,
    /// The planner dies at 200 s (nothing changes for a decentralized algorithm).
    PlannerKilled200,
}

/// The latencies (ticks) of the grid.
pub const GRID_LATENCIES: [u32; 6] = [0, 5, 10, 15, 20, 40];
/// The i.i.d. losses (per mille) of the grid.
pub const GRID_LOSSES: [u16; 3] = [0, 100, 300];
/// The latencies (ticks) run over the bursty radio.
pub const BURSTY_LATENCIES: [u32; 3] = [0, 10, 20];

/// The bursty radio of the table: each UAV's radio fades (enters the bad state) with
/// probability 0.02 per tick and recovers with 0.1 (bursts of 1 s on average, bad a sixth of
/// the time); a message is lost with probability 0.9 while either end is bad, never while
/// both are good. Mean loss: 0.15 on a link to the station, 0.9 · 11/36 ≈ 0.28 between UAVs.
pub const BURSTY: (f64, f64, f64) = (0.02, 0.1, 0.9);

impl RadioCase {
    /// Every case, in report order: the grid (latency-major), the bursty radio, the station,
    /// the planner.
    pub fn all() -> Vec<RadioCase> {
        let grid = GRID_LATENCIES.into_iter().flat_map(|latency| {
            GRID_LOSSES.into_iter().map(move |loss_permille| RadioCase::Link { latency, loss_permille })
        });
        grid.chain(BURSTY_LATENCIES.into_iter().map(|latency| RadioCase::Bursty { latency }))
            .chain([RadioCase::StationCorner600, RadioCase::PlannerKilled200])
            .collect()
    }

    /// The case's name (the variant is `<case>/<algorithm>`).
    pub fn name(self) -> String {
        match self {
            RadioCase::Link { latency, loss_permille } => {
                format!("latency-{latency}-loss-{}", f64::from(loss_permille) / 1000.0)
            }
            RadioCase::Bursty { latency } => format!("latency-{latency}-bursty"),
            RadioCase::StationCorner600 => "station-corner-600m".to_owned(),
            RadioCase::PlannerKilled200 => "planner-killed-200s".to_owned(),
        }
    }

    /// What the case says, for the page.
    pub fn describe(self) -> String {
        match self {
            RadioCase::Link { latency, loss_permille } => format!(
                "latency {latency} ticks ({:.1} s), loss {}",
                f64::from(latency) / 10.0,
                f64::from(loss_permille) / 1000.0
            ),
            RadioCase::Bursty { latency } => {
                format!("latency {latency} ticks ({:.1} s), bursty loss", f64::from(latency) / 10.0)
            }
            RadioCase::StationCorner600 => "ground station at (0, 0), range 600 m".to_owned(),
            RadioCase::PlannerKilled200 => "planner killed at 200 s".to_owned(),
        }
    }

    fn apply(self, sc: &mut Scenario) {
        let r = &mut sc.radio;
        match self {
            RadioCase::Link { latency, loss_permille } => {
                (r.latency_ticks, r.assignment_latency_ticks) = (latency, latency);
                r.packet_loss = f64::from(loss_permille) / 1000.0;
            }
            RadioCase::Bursty { latency } => {
                (r.latency_ticks, r.assignment_latency_ticks) = (latency, latency);
                r.packet_loss = 0.0;
                (r.burst_enter, r.burst_exit, r.burst_loss) = BURSTY;
            }
            RadioCase::StationCorner600 => (r.station, r.station_range_m) = ([0.0, 0.0], 600.0),
            RadioCase::PlannerKilled200 => sc.planner.kill_at_s = Some(200.0),
        }
    }
}

/// One contestant of a bench: an algorithm, for CoordField possibly with a term switched off,
/// possibly under a radio case.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Variant {
    pub name: String,
    pub algorithm: Algorithm,
    pub ablation: Option<Ablation>,
    pub radio: Option<RadioCase>,
}

impl Variant {
    fn plain(a: Algorithm) -> Self {
        Self { name: a.name().to_owned(), algorithm: a, ablation: None, radio: None }
    }

    fn ablated(ab: Ablation) -> Self {
        Self { name: ab.variant_name().to_owned(), algorithm: Algorithm::Coordfield, ablation: Some(ab), radio: None }
    }

    fn under(case: RadioCase, a: Algorithm) -> Self {
        Self { name: format!("{}/{}", case.name(), a.name()), algorithm: a, ablation: None, radio: Some(case) }
    }

    /// The variant by its name (`hungarian`, `coordfield-no-vortex`, …): the algorithm names
    /// of [`AlgorithmArg`], then the ablation variants.
    pub fn from_name(name: &str) -> Option<Self> {
        AlgorithmArg::from_name(name)
            .map(|a| Self::plain(a.0))
            .or_else(|| Ablation::ALL.into_iter().find(|a| a.variant_name() == name).map(Self::ablated))
    }

    /// Set `sc` up for this variant.
    pub fn apply(&self, sc: &mut Scenario) {
        sc.algorithm = self.algorithm;
        if let Some(case) = self.radio {
            case.apply(sc);
        }
        let f = &mut sc.field;
        match self.ablation {
            None => {}
            Some(Ablation::Vortex) => f.vortex = false,
            Some(Ablation::Pressure) => f.pressure = false,
            Some(Ablation::Viscosity) => f.viscosity = false,
            Some(Ablation::TypeMatching) => f.type_matching = false,
            Some(Ablation::Workload) => f.workload = false,
            Some(Ablation::ClaimTiming) => f.claim_timing = false,
            Some(Ablation::DeadReckoning) => f.dead_reckoning = false,
            Some(Ablation::FinishAreas) => f.finish_areas = false,
            Some(Ablation::Tail) => f.tail_s = 0.0,
            Some(Ablation::Scarcity) => f.scarcity = false,
        }
    }
}

/// The ablation set: CoordField as configured, then one variant per switched-off term.
pub fn ablation_variants() -> Vec<Variant> {
    std::iter::once(Variant::plain(Algorithm::Coordfield))
        .chain(Ablation::ALL.into_iter().map(Variant::ablated))
        .collect()
}

/// The algorithms of the radio table: CoordField, the strongest centralized planner, the
/// decentralized auction.
pub const RADIO_ALGORITHMS: [Algorithm; 3] = [Algorithm::Coordfield, Algorithm::Hungarian, Algorithm::Cbba];

/// The radio set: for each of [`RADIO_ALGORITHMS`], every case of [`RadioCase::all`] (the
/// grid's first point is latency 0 and no loss, as the default scenario is).
pub fn radio_variants() -> Vec<Variant> {
    let cases = RadioCase::all();
    RADIO_ALGORITHMS.into_iter().flat_map(|a| cases.iter().map(move |c| Variant::under(*c, a))).collect()
}

/// One name of `--algorithms`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Pick {
    /// `all`: every algorithm this build has.
    All,
    Variant(Variant),
}

/// `--algorithms all|a,b,...`: the names in order (blank ones skipped). An unknown name is
/// rejected by the command-line parser, naming it and the names there are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Selection(pub Vec<Pick>);

impl std::str::FromStr for Selection {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let mut picks = Vec::new();
        for name in text.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            if name == "all" {
                picks.push(Pick::All);
                continue;
            }
            let Some(v) = Variant::from_name(name) else {
                let names: Vec<&str> = Algorithm::ALL.iter().map(|a| a.name()).collect();
                return Err(format!(
                    "unknown algorithm {name:?}; the names are all, {} and the ablation variants {}",
                    names.join(", "),
                    Ablation::ALL.map(Ablation::variant_name).join(", ")
                ));
            };
            picks.push(Pick::Variant(v));
        }
        Ok(Self(picks))
    }
}

/// The variants a bench runs, from `--algorithms` and `--ablation`, in order, without
/// repeats. An algorithm this build cannot run is bad input that names it.
pub fn select_variants(selection: Option<&Selection>, ablation: bool, available: &[Algorithm]) -> Result<Vec<Variant>> {
    let mut list: Vec<Variant> = Vec::new();
    let all = || available.iter().copied().map(Variant::plain).collect::<Vec<_>>();
    match selection {
        None if !ablation => list.extend(all()),
        None => {}
        Some(Selection(picks)) => {
            for pick in picks {
                match pick {
                    Pick::All => list.extend(all()),
                    Pick::Variant(v) if available.contains(&v.algorithm) => list.push(v.clone()),
                    Pick::Variant(v) => {
                        let names: Vec<&str> = available.iter().map(|a| a.name()).collect();
                        return Err(bad(format!(
                            "unavailable algorithm {:?}; this build has: {} (and the ablation variants {})",
                            v.name,
                            names.join(", "),
                            Ablation::ALL.map(Ablation::variant_name).join(", ")
                        )));
                    }
                }
            }
        }
    }
    if ablation {
        list.extend(ablation_variants());
    }
    let mut seen = std::collections::HashSet::new();
    list.retain(|v| seen.insert(v.name.clone()));
    if list.is_empty() {
        return Err(bad("--algorithms names no algorithm"));
    }
    Ok(list)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;
    use crate::output::BadInput;

    fn select(text: Option<&str>, ablation: bool, avail: &[Algorithm]) -> Result<Vec<String>> {
        let selection = text.map(|t| t.parse::<Selection>().unwrap());
        Ok(select_variants(selection.as_ref(), ablation, avail)?.into_iter().map(|v| v.name).collect())
    }

    #[test]
    fn variants_are_selected_in_order_without_repeats_and_unavailable_ones_are_bad_input() {
        let avail = [Algorithm::Coordfield, Algorithm::Astar, Algorithm::Hungarian];
        assert_eq!(select(None, false, &avail).unwrap(), ["coordfield", "astar", "hungarian"]);
        assert_eq!(select(Some("all"), false, &avail).unwrap(), ["coordfield", "astar", "hungarian"]);
        assert_eq!(
            select(Some("hungarian, coordfield,hungarian"), false, &avail).unwrap(),
            ["hungarian", "coordfield"]
        );
        let abl = select(None, true, &avail).unwrap();
        assert_eq!(abl.len(), 1 + Ablation::ALL.len());
        assert_eq!(abl[0], "coordfield");
        assert!(abl.contains(&"coordfield-no-type-matching".to_owned()));
        let both = select(Some("hungarian,coordfield"), true, &avail).unwrap();
        assert_eq!(both.len(), 2 + Ablation::ALL.len());
        assert_eq!(&both[..2], ["hungarian", "coordfield"]);
        assert_eq!(select(Some("coordfield-no-vortex"), false, &avail).unwrap(), ["coordfield-no-vortex"]);
        for wrong in ["cbba", "", " , "] {
            let e = select(Some(wrong), false, &avail).unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some(), "{wrong}: {e}");
            if wrong.contains(char::is_alphanumeric) {
                assert!(e.to_string().contains(wrong), "{e}");
            }
        }
    }

    #[test]
    fn an_unknown_name_in_the_list_is_rejected_by_name() {
        let e = "coordfield,warpdrive".parse::<Selection>().unwrap_err();
        assert!(e.contains("\"warpdrive\"") && e.contains("hungarian") && e.contains("coordfield-no-vortex"), "{e}");
        assert_eq!(
            "all, hungarian".parse::<Selection>().unwrap(),
            Selection(vec![Pick::All, Pick::Variant(Variant::from_name("hungarian").unwrap())])
        );
    }

    #[test]
    fn ablation_variants_switch_exactly_their_term_off() {
        let base = Scenario::builtin();
        for v in ablation_variants() {
            let mut sc = base.clone();
            v.apply(&mut sc);
            assert_eq!(sc.algorithm, Algorithm::Coordfield);
            let f = sc.field;
            let off = [
                !f.vortex,
                !f.pressure,
                !f.viscosity,
                !f.type_matching,
                !f.workload,
                !f.claim_timing,
                !f.dead_reckoning,
                !f.finish_areas,
                f.tail_s == 0.0,
                !f.scarcity,
            ];
            let expected = Ablation::ALL.map(|a| v.ablation == Some(a));
            assert_eq!(off, expected, "{}", v.name);
        }
    }

    #[test]
    fn the_radio_table_runs_every_point_of_the_grid_and_the_bursty_radio_for_each_algorithm() {
        let sut = radio_variants();
        let per = GRID_LATENCIES.len() * GRID_LOSSES.len() + BURSTY_LATENCIES.len() + 2;
        assert_eq!(sut.len(), RADIO_ALGORITHMS.len() * per);
        let names: std::collections::HashSet<&str> = sut.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names.len(), sut.len(), "names are unique");
        let base = Scenario::builtin();
        let mut grid = std::collections::BTreeSet::new();
        for v in &sut {
            let mut sc = base.clone();
            v.apply(&mut sc);
            assert_eq!(sc.algorithm, v.algorithm);
            let r = sc.radio;
            match v.radio {
                Some(RadioCase::Link { latency, loss_permille }) => {
                    assert_eq!((r.latency_ticks, r.assignment_latency_ticks), (latency, latency));
                    assert_eq!(r.packet_loss, f64::from(loss_permille) / 1000.0);
                    assert_eq!(r.burst_enter, 0.0, "{}", v.name);
                    grid.insert((v.algorithm.name(), latency, loss_permille));
                }
                Some(RadioCase::Bursty { latency }) => {
                    assert_eq!(r.latency_ticks, latency);
                    assert_eq!((r.burst_enter, r.burst_exit, r.burst_loss, r.packet_loss), (0.02, 0.1, 0.9, 0.0));
                    assert!(sc.validate(None).is_ok(), "{}", v.name);
                }
                Some(RadioCase::StationCorner600) => assert_eq!(r.station_range_m, 600.0),
                Some(RadioCase::PlannerKilled200) => assert_eq!(sc.planner.kill_at_s, Some(200.0)),
                None => panic!("{} has no radio case", v.name),
            }
        }
        assert_eq!(grid.len(), RADIO_ALGORITHMS.len() * GRID_LATENCIES.len() * GRID_LOSSES.len());
    }
}
