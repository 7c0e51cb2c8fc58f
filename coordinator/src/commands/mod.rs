//! One module per subcommand, each with its `Args` and its `pub fn run(args)`; the command
//! line ([`crate::cli`]) names them and dispatches to them ([`crate::cli::Command::run`]).

use std::path::Path;

use anyhow::Result;

pub mod agent;
pub mod agents;
pub mod bench;
pub mod chaos;
pub mod clean;
pub mod latency;
pub mod latency_peer;
pub mod map;
pub mod parse;
pub mod parse_bench;
pub mod replay;
pub mod run;
pub mod tune;
pub mod world;
pub mod zenoh_peer;

/// Most bytes read of a JSON document another process or command wrote (a world result, a
/// bench document, agent statistics).
pub const MAX_DOCUMENT_BYTES: u64 = 64 << 20;

/// Write `contents` to `path` whole or not at all, never through a link planted at its name
/// ([`ipc_types::files::write_atomic`]), naming the file in the error.
pub(crate) fn write_file(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    Ok(ipc_types::files::write_atomic(path, "output", contents.as_ref())?)
}

/// `YYYYMMDD-HHMMSS` (UTC) for default output folder names.
pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// Days since 1970-01-01 to (year, month, day) (Howard Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_are_right() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(20_800), (2026, 12, 13));
    }
}
