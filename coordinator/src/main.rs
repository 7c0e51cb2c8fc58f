//! `coordfield`: run the decentralized CoordField swarm and report on it.
//! See `docs/CONTRACT.md` for what users and scripts rely on.

fn main() -> std::process::ExitCode {
    coordinator::run()
}
