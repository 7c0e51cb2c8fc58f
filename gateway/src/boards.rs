//! State boards as a gateway sees them: mirrors it writes for agents on other hosts, and
//! readers of the boards it forwards.

use std::collections::HashMap;

use iceoryx2::prelude::Node;
use ipc_types::channels::{Board, BoardReader, BoardWriter, ChannelError, RunConfig, Svc};
use ipc_types::{AgentState, NO_BOARD};

/// The mirror boards one gateway thread writes: `state/<id>/<board>` of UAVs whose agents
/// run elsewhere, each with the gateway as its one writer. Kept for the whole run (readers
/// hold them open, and a rejoining agent keeps its board).
#[derive(Default)]
pub(crate) struct Mirrors {
    boards: HashMap<(u32, u16), (Board, BoardWriter)>,
}

impl Mirrors {
    /// Make sure the mirror of board `board` of UAV `id` exists.
    pub(crate) fn ensure(&mut self, rc: &RunConfig, node: &Node<Svc>, id: u32, board: u16) -> Result<(), ChannelError> {
        if board == NO_BOARD || self.boards.contains_key(&(id, board)) {
            return Ok(());
        }
        let b = rc.create_state_board_numbered(node, id, board)?;
        let w = BoardWriter::new(&b, id)?;
        self.boards.insert((id, board), (b, w));
        Ok(())
    }

    /// Write `state` to the mirror of board `board` of its UAV (made if need be).
    pub(crate) fn write(
        &mut self,
        rc: &RunConfig,
        node: &Node<Svc>,
        board: u16,
        state: &AgentState,
    ) -> Result<(), ChannelError> {
        self.ensure(rc, node, state.id, board)?;
        if let Some((_, w)) = self.boards.get(&(state.id, board)) {
            w.write(state);
        }
        Ok(())
    }
}

impl core::fmt::Debug for Mirrors {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Mirrors").field("boards", &self.boards.len()).finish()
    }
}

/// Readers of one board per UAV, following the board number each UAV is known by.
#[derive(Debug)]
pub(crate) struct Readers {
    /// Per UAV: the board number followed and its reader (`None`: not open yet; retried).
    slots: Vec<Option<(u16, Option<BoardReader>)>>,
}

impl Readers {
    pub(crate) fn new(n: usize) -> Self {
        Self { slots: (0..n).map(|_| None).collect() }
    }

    /// Follow board `board` of UAV `id` (one try to open it now; retried at the next call).
    pub(crate) fn follow(&mut self, rc: &RunConfig, node: &Node<Svc>, id: u32, board: u16) {
        let Some(slot) = self.slots.get_mut(id as usize) else { return };
        if board == NO_BOARD {
            return;
        }
        if slot.as_ref().is_some_and(|(b, r)| *b == board && r.is_some()) {
            return;
        }
        let reader = rc.open_state_board(node, id, board).and_then(|b| BoardReader::new(&b, id)).ok();
        *slot = Some((board, reader));
    }

    /// Is board `board` of UAV `id` followed and open?
    pub(crate) fn is_open(&self, id: u32, board: u16) -> bool {
        self.slots.get(id as usize).and_then(Option::as_ref).is_some_and(|(b, r)| *b == board && r.is_some())
    }

    /// The state of `tick` of UAV `id`, if its followed board holds it, with the board's number.
    pub(crate) fn state_of(&self, id: u32, tick: u64) -> Option<(u16, AgentState)> {
        let (board, reader) = self.slots.get(id as usize)?.as_ref()?;
        let s = reader.as_ref()?.slot_of(tick);
        (s.tick == tick && s.id == id).then_some((*board, s))
    }
}
