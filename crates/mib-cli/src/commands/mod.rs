//! One module per subcommand.

pub mod calibrate;
pub mod eval;
pub mod export;
pub mod fill;
pub mod info;
