//! Every integration test of the workspace that runs the `coordfield` binary, the whole
//! swarm end to end, or checks the repository, in one test binary (as ripgrep and iceoryx2
//! do): one link instead of twelve, and `CARGO_BIN_EXE_coordfield` names the binary cargo
//! built for this very test run.

mod agent_in_world;
mod bench;
mod chaos;
mod cli;
mod code_shape;
mod docs;
mod e2e;
mod figures;
mod inproc;
mod mavlink;
mod openai;
mod parse;
