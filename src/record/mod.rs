//! Recording: the recorder process that writes a run's frames into MCAP files, the channels
//! (topics, JSON schemas, messages) those files hold, and reading them back.

pub mod channels;
pub mod export;
pub mod file;
pub mod recorder;
pub mod repair;
