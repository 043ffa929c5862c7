//! All integration tests of `partitioners` in one binary, so the suite links once.
mod suite;
