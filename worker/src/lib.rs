//! The stateless kinevo worker: lease a job from the master, run its trials on every local core
//! with sim-core, report the fitness components, repeat; reconnect with backoff when the master
//! is away. It keeps nothing the master needs, only a cache of experiment definitions by hash.
//!
//! The loop lands together with sim-core's trial runner; this crate holds the workspace place.
