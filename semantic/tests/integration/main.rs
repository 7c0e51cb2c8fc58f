//! The integration tests of the `semantic` crate, in one test binary (as in every crate of
//! the workspace): the `openai` backend against a local HTTP server, and the crate's edges.

mod edges;
mod openai;
