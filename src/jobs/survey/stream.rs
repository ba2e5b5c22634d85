//! What every stream of samples shares: a batch's samples as the transport read them, the
//! messages of a stream (a config, then batches), and the problems of a message out of place.

use super::Batch;
use crate::jobs::columns::SampleColumns;
use crate::jobs::{JobError, SampleSpec};

/// The title of a refused batch's problems.
pub const BATCH_TITLE: &str = "invalid stream samples";
/// The title of a refused config's problems.
pub const CONFIG_TITLE: &str = "invalid stream config";
/// The title of a message out of place.
pub const STREAM_TITLE: &str = "invalid stream";

/// A batch's samples as the transport read them.
#[derive(Debug)]
pub enum SampleBatch {
    /// As objects (pointers `/samples/{index in the stream}/…`).
    Rows(Vec<SampleSpec>),
    /// As columns (pointers `/samples/columns/…`).
    Columns(SampleColumns),
}

impl SampleBatch {
    /// The batch of these samples, the first of them `first` in the stream (pointers
    /// `/samples/{index in the stream}/…` or `/samples/columns/…`); columns whose lengths do
    /// not agree are refused.
    pub fn into_batch(self, first: usize) -> Result<Batch, JobError> {
        match self {
            SampleBatch::Rows(specs) => Ok(Batch::rows(specs, "/samples", first, BATCH_TITLE)),
            SampleBatch::Columns(cols) => {
                Batch::columns(cols, "/samples/columns", first, BATCH_TITLE)
            }
        }
    }
}

/// The problem of a first message that is not a config.
pub fn config_first() -> JobError {
    JobError::field(
        STREAM_TITLE,
        "/config",
        "the first message must be a config",
    )
}

/// The problem of a config sent again, after the first message.
pub fn second_config() -> JobError {
    JobError::field(
        STREAM_TITLE,
        "/config",
        "the config may be sent only once, first",
    )
}

/// The problem of a message with neither a config nor a batch.
pub fn empty_message() -> JobError {
    JobError::field(
        STREAM_TITLE,
        "/batch",
        "a message must hold a config or a batch",
    )
}

/// One message of a stream (`C` its config), decoded by the transport. A message whose config could not be read
/// is `Config(Err(..))`; a batch whose samples could not be read is `Batch { samples: Err(..) }`,
/// with its length still given, since its samples count in the stream's indices.
#[derive(Debug)]
pub enum Message<C> {
    Config(Result<C, JobError>),
    Batch {
        len: usize,
        samples: Result<SampleBatch, JobError>,
    },
    /// Neither a config nor a batch.
    Empty,
}

impl<C> Message<C> {
    /// The config of a stream's first message: its problem if it could not be read, and
    /// [`config_first`] if it is not a config.
    pub fn first_config(self) -> Result<C, JobError> {
        match self {
            Message::Config(c) => c,
            _ => Err(config_first()),
        }
    }
}
