//! What every job is run with: the limits on its size and its deadline.

use std::time::Instant;

use super::JobError;

/// Limits on the size of one job, configurable at start-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Samples of a localize job, stations or line points of a simulate job.
    pub max_samples: usize,
    /// Rotations of a calibrate job.
    pub max_rotations: usize,
    /// Samples of a joint fit (its Jacobian is 12 × samples × 9 numbers).
    pub max_joint_samples: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_samples: 1_000_000,
            max_rotations: 10_000,
            max_joint_samples: 200_000,
        }
    }
}

/// What a job may use: its limits and the instant by which it must be done.
#[derive(Debug, Clone, Copy)]
pub struct JobContext {
    pub limits: Limits,
    pub deadline: Option<Instant>,
}

impl JobContext {
    pub fn new(limits: Limits) -> Self {
        Self {
            limits,
            deadline: None,
        }
    }

    /// Fail with a timeout once the deadline has passed; jobs call this between chunks.
    pub fn check_deadline(&self) -> Result<(), JobError> {
        match self.deadline {
            Some(d) if Instant::now() >= d => Err(JobError::timeout()),
            _ => Ok(()),
        }
    }
}
