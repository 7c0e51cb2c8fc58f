//! The command line (CONTRACT.md) as a clap tree: the subcommands and their options, and
//! [`Command::run`], which hands each to its module. What each one does is in
//! [`crate::commands`]; the options several share are in [`crate::args`] and
//! [`crate::output::OutputArgs`].

use clap::{Parser, Subcommand};

use crate::commands;

#[derive(Debug, Parser)]
#[command(
    name = "coordfield",
    version,
    about = "CoordField: coordination-field task allocation for a heterogeneous UAV swarm"
)]
pub struct Cli {
    /// On an error, print its details (causes, the child's log lines, the uncut input)
    /// after the one-line reason.
    #[arg(short = 'v', long, global = true)]
    pub verbose: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one episode: the world process plus one process per UAV (or all in one process).
    Run(commands::run::RunArgs),
    /// Run some of a run's agents on this host, for a world on another (`run --listen`).
    Agents(commands::agents::AgentsArgs),
    /// The semantic module alone: an instruction to task tuples.
    Parse(commands::parse::ParseArgs),
    /// The semantic module's accuracy on a labeled dataset (TPA).
    ParseBench(commands::parse_bench::ParseBenchArgs),
    /// The city's named places (the gazetteer instructions can name).
    Map(commands::map::MapArgs),
    /// Many rounds of many algorithms, with confidence intervals.
    Bench(commands::bench::BenchArgs),
    /// Equal tuning: the same search over each algorithm's declared parameters on the tuning seeds.
    Tune(commands::tune::TuneArgs),
    /// A recorded run (its trace) as one self-contained HTML page that animates it.
    Replay(commands::replay::ReplayArgs),
    /// Fault injection: kill or hang agents mid-run, compare with the no-fault baseline.
    Chaos(commands::chaos::ChaosArgs),
    /// The IPC and control loop, measured against raw iceoryx2 on this machine.
    Latency(commands::latency::LatencyArgs),
    /// Remove every file (shared memory, iceoryx2 records) of runs that are no longer alive.
    Clean(commands::clean::CleanArgs),
    /// The peer process of `latency`'s raw ping-pong.
    #[command(hide = true)]
    LatencyPeer(commands::latency_peer::PeerArgs),
    /// The echo end of `latency --across-namespaces`' raw Zenoh round trip.
    #[command(hide = true)]
    ZenohEcho(commands::zenoh_peer::EchoArgs),
    /// The ping end of `latency --across-namespaces`' raw Zenoh round trip.
    #[command(hide = true)]
    ZenohPing(commands::zenoh_peer::PingArgs),
    /// The world process of a run (started by `run`; also the `world` binary).
    #[command(hide = true)]
    World(commands::world::WorldArgs),
    /// One agent process of a run (started by `run`; also the `uav-agent` binary).
    #[command(hide = true)]
    Agent(commands::agent::AgentArgs),
}

impl Command {
    /// Run the parsed command.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Command::Run(args) => commands::run::run(args),
            Command::Agents(args) => commands::agents::run(args),
            Command::Map(args) => commands::map::run(args),
            Command::Parse(args) => commands::parse::run(args),
            Command::ParseBench(args) => commands::parse_bench::run(args),
            Command::Bench(args) => commands::bench::run(args),
            Command::Tune(args) => commands::tune::run(args),
            Command::Replay(args) => commands::replay::run(args),
            Command::Chaos(args) => commands::chaos::run(args),
            Command::Latency(args) => commands::latency::run(args),
            Command::Clean(args) => commands::clean::run(args),
            Command::LatencyPeer(args) => commands::latency_peer::run(args),
            Command::ZenohEcho(args) => commands::zenoh_peer::echo(args),
            Command::ZenohPing(args) => commands::zenoh_peer::ping(args),
            Command::World(args) => commands::world::run(args),
            Command::Agent(args) => commands::agent::run(args),
        }
    }

    /// The hidden child processes a supervisor starts: they keep the default signal actions.
    pub fn is_child(&self) -> bool {
        matches!(
            self,
            Command::World(_)
                | Command::Agent(_)
                | Command::LatencyPeer(_)
                | Command::ZenohEcho(_)
                | Command::ZenohPing(_)
        )
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn the_command_line_definition_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }

    fn scenario_of(args: &[&str]) -> crate::args::ScenarioArgs {
        let cli = Cli::try_parse_from(std::iter::once("coordfield").chain(args.iter().copied()))
            .unwrap_or_else(|e| panic!("{args:?}: {e}"));
        match cli.command {
            Command::Run(a) => a.scenario,
            Command::Chaos(a) => a.scenario,
            Command::Latency(a) => a.scenario,
            Command::Bench(a) => a.scenario,
            other => panic!("no scenario options: {other:?}"),
        }
    }

    #[test]
    fn chaos_and_latency_default_to_twenty_uavs_and_run_and_bench_keep_the_scenarios_fleet() {
        assert_eq!(scenario_of(&["chaos"]).uavs, Some(20));
        assert_eq!(scenario_of(&["latency"]).uavs, Some(20));
        assert_eq!(scenario_of(&["chaos", "--uavs", "4"]).uavs, Some(4));
        assert_eq!(scenario_of(&["run"]).uavs, None);
        assert_eq!(scenario_of(&["bench"]).uavs, None);
        let run = scenario_of(&["run", "--scenario", "s.toml", "--uavs", "3", "--seed", "7", "--duration", "60"]);
        assert_eq!(
            run,
            crate::args::ScenarioArgs {
                scenario: Some("s.toml".into()),
                uavs: Some(3),
                seed: Some(7),
                duration: Some(60.0)
            }
        );
    }

    #[test]
    fn an_unknown_algorithm_is_rejected_by_the_parser_naming_it() {
        for args in [&["run", "--algorithm", "magic"][..], &["bench", "--algorithms", "coordfield,magic"][..]] {
            let e = Cli::try_parse_from(std::iter::once("coordfield").chain(args.iter().copied())).unwrap_err();
            assert!(e.use_stderr() && e.to_string().contains("magic"), "{e}");
        }
    }
}
