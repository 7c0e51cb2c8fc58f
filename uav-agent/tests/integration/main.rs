//! The agent's integration tests in one test binary: the `uav-agent` binary as a process,
//! and the information rule and the paper's control on hand-made observations. (The decision
//! in a real world episode is tested in `coordinator/tests/integration/`, which may link the
//! world; this crate may not.)

mod assignment;
mod information;
mod process;

use citymap::geom::Vec2;
use ipc_types::{TaskWire, task_kind};

/// A patrol area of 8 × 8 cells of 37.5 m around `centre`, as the broadcast gives it.
fn patrol_area(id: u32, centre: Vec2) -> TaskWire {
    TaskWire {
        id,
        kind: task_kind::PATROL,
        pos: [centre.x, centre.y],
        radius: 150.0,
        sigma: 150.0,
        urgency: 0.5,
        service_s: 0.0,
        grid_origin: [centre.x - 150.0, centre.y - 150.0],
        cell_size: 37.5,
        cells: u64::MAX,
        deadline: 600.0,
        ..TaskWire::EMPTY
    }
}
