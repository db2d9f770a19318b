//! Collision: the paper's grid checker (section 3.3) in paper and certified modes, and
//! an exact continuous checker on parry3d that measures when the grid approximation
//! lies. Validity of a motion lives here; who searches lives in `planner`.

pub mod checker;
pub mod cross_check;
pub mod exact;
pub mod grid;
pub mod motion;
pub mod obstacles;
pub mod validity;

pub use checker::{CheckMode, GridChecker, SetupError, Verdict};
pub use exact::{ExactChecker, ExactVerdict};
pub use grid::{CellSet, Grid, GridError};
pub use obstacles::{ObstacleBox, ObstacleError, ObstacleField, ObstacleShape};
pub use validity::{Confirmation, Confirmed, Refusing, ValidityChecker};
