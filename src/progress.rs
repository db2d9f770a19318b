//! How long work reports its progress: a leaf every layer may take (the collision
//! cross-check, the planner's experiments, the twin's sweeps); the CLI implements it as a
//! terminal bar on stderr, the library's callers pass [`Silent`].

/// Reports a long run's progress (a terminal bar in the CLI).
pub trait Progress: Sync {
    /// A new stage starts, with this label.
    fn stage(&self, _label: &str) {}
    /// One unit of work finished.
    fn tick(&self) {}
}

/// Reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;
impl Progress for Silent {}
