//! The job pool: jobs are CPU work, so they run on a rayon pool of their own (a large job spreads
//! over every core), never on the async runtime. A bounded number of jobs may be running or
//! waiting at once; past that a job is refused at once (503 / RESOURCE_EXHAUSTED) instead of
//! queueing without bound. Each job gets a deadline it checks between chunks of work. Beside
//! the count of jobs, a [`Budget`] bounds the bytes admitted jobs will hold at once
//! (`--max-inflight-bytes`): a request whose job would take the budget past its limit is
//! refused at once the same way.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::{Semaphore, oneshot};

use crate::jobs::{JobContext, JobError, JobErrorKind, Limits};

/// The bytes that the jobs admitted may hold at once. A job's reservation ([`Held`]) is made
/// before its body is read where its length is known, grown once its request says more, and
/// given back when its answer has been sent.
#[derive(Clone, Debug)]
pub struct Budget {
    /// Bytes; `usize::MAX`: no limit.
    limit: usize,
    held: Arc<AtomicUsize>,
}

impl Budget {
    pub fn new(limit: usize) -> Self {
        Self {
            limit,
            held: Arc::new(AtomicUsize::new(0)),
        }
    }

    /// No limit: every reservation is taken.
    pub fn unlimited() -> Self {
        Self::new(usize::MAX)
    }

    /// The limit, bytes (`usize::MAX`: none).
    pub fn limit(&self) -> usize {
        self.limit
    }

    /// Bytes held now.
    pub fn held(&self) -> usize {
        self.held.load(Ordering::Relaxed)
    }

    /// Reserve `bytes` for job `job`: refused at once with 503 (retry shortly) while the jobs
    /// admitted hold too much for it, and with 413 when it alone is more than the whole budget.
    pub fn hold(&self, job: &'static str, bytes: usize) -> Result<Held, JobError> {
        let mut held = Held {
            budget: self.clone(),
            bytes: 0,
            job,
        };
        held.grow_to(bytes)?;
        Ok(held)
    }

    /// Take `bytes` more, if they fit.
    fn take(&self, job: &'static str, bytes: usize) -> Result<(), JobError> {
        if self.limit == usize::MAX || bytes == 0 {
            return Ok(());
        }
        if bytes > self.limit {
            metrics::counter!("magtensor_jobs_rejected_total", "job" => job, "reason" => "memory")
                .increment(1);
            return Err(JobError::too_large_for_memory(bytes, self.limit));
        }
        self.held
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |h| {
                (h.saturating_add(bytes) <= self.limit).then(|| h + bytes)
            })
            .map(|_| ())
            .map_err(|_| {
                metrics::counter!("magtensor_jobs_rejected_total", "job" => job, "reason" => "memory").increment(1);
                JobError::memory_busy()
            })
    }
}

/// Bytes reserved in a [`Budget`] for one job, given back when dropped.
#[derive(Debug)]
pub struct Held {
    budget: Budget,
    bytes: usize,
    job: &'static str,
}

impl Held {
    /// Hold `bytes` in all, if that is more than is held already.
    pub fn grow_to(&mut self, bytes: usize) -> Result<(), JobError> {
        if bytes <= self.bytes {
            return Ok(());
        }
        let more = bytes - self.bytes;
        if self.budget.limit != usize::MAX && bytes > self.budget.limit {
            return self.budget.take(self.job, bytes);
        }
        self.budget.take(self.job, more)?;
        self.bytes = bytes;
        Ok(())
    }

    /// The bytes held.
    pub fn bytes(&self) -> usize {
        self.bytes
    }
}

impl Drop for Held {
    fn drop(&mut self) {
        if self.budget.limit != usize::MAX && self.bytes > 0 {
            self.budget.held.fetch_sub(self.bytes, Ordering::AcqRel);
        }
    }
}

#[derive(Clone)]
pub struct JobPool {
    pool: Arc<rayon::ThreadPool>,
    budget: Budget,
    slots: Arc<Semaphore>,
    /// Jobs admitted since start.
    admitted: Arc<AtomicU64>,
    max_jobs: usize,
    timeout: Duration,
    limits: Limits,
}

impl JobPool {
    /// `threads` workers (0: one per core), at most `max_jobs` jobs admitted at once.
    pub fn new(
        threads: usize,
        max_jobs: usize,
        timeout: Duration,
        limits: Limits,
        budget: Budget,
    ) -> Result<Self, rayon::ThreadPoolBuildError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("magtensor-job-{i}"))
            .build()?;
        Ok(Self {
            pool: Arc::new(pool),
            budget,
            slots: Arc::new(Semaphore::new(max_jobs)),
            admitted: Arc::new(AtomicU64::new(0)),
            max_jobs,
            timeout,
            limits,
        })
    }

    /// Jobs running or waiting now.
    pub fn in_flight(&self) -> usize {
        self.max_jobs - self.slots.available_permits()
    }

    /// Jobs admitted since the pool started.
    pub fn admitted(&self) -> u64 {
        self.admitted.load(Ordering::Relaxed)
    }

    /// The bytes the admitted jobs may hold.
    pub fn budget(&self) -> &Budget {
        &self.budget
    }

    pub fn max_jobs(&self) -> usize {
        self.max_jobs
    }

    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// Run `job` on the pool, or refuse it at once when every slot is taken. The future is
    /// boxed: with its timer and the job it captures it is over a kilobyte, and a caller's
    /// future that holds it (a handler with a small inline branch too) would be copied whole
    /// on its way into the router's boxes on every request.
    pub fn run<T, F>(
        &self,
        job_name: &'static str,
        job: F,
    ) -> Pin<Box<dyn Future<Output = Result<T, JobError>> + Send + '_>>
    where
        T: Send + 'static,
        F: FnOnce(&JobContext) -> Result<T, JobError> + Send + 'static,
    {
        Box::pin(async move {
            let Ok(permit) = self.slots.clone().try_acquire_owned() else {
                metrics::counter!("magtensor_jobs_rejected_total", "job" => job_name, "reason" => "overload").increment(1);
                return Err(JobError::overloaded());
            };
            self.admitted.fetch_add(1, Ordering::Relaxed);
            self.spawn(job_name, permit, job).await
        })
    }

    /// Run a job of a few microseconds where the caller is, holding a slot like any job: the
    /// hop to the pool and back would cost more than the job itself.
    pub fn run_inline<T>(
        &self,
        job_name: &'static str,
        job: impl FnOnce(&JobContext) -> Result<T, JobError>,
    ) -> Result<T, JobError> {
        // Borrowed: the permit lives only for this call (no reference count to touch).
        let Ok(_permit) = self.slots.try_acquire() else {
            metrics::counter!("magtensor_jobs_rejected_total", "job" => job_name, "reason" => "overload").increment(1);
            return Err(JobError::overloaded());
        };
        self.admitted.fetch_add(1, Ordering::Relaxed);
        // No deadline: a job of microseconds cannot reach the request timeout, and reading the
        // clock for it (and again at each check) would cost more than the checks are worth.
        let ctx = JobContext::new(self.limits);
        catch_unwind(AssertUnwindSafe(|| job(&ctx))).unwrap_or_else(|_| {
            tracing::error!(job = job_name, "job panicked");
            Err(JobError::new(
                JobErrorKind::Internal,
                "internal error",
                "the job failed unexpectedly",
            ))
        })
    }

    /// Run `job` once a slot is free, waiting up to the request timeout for one: the
    /// back-pressure a stream wants (its client slows down instead of losing the stream).
    pub async fn run_waiting<T, F>(&self, job_name: &'static str, job: F) -> Result<T, JobError>
    where
        T: Send + 'static,
        F: FnOnce(&JobContext) -> Result<T, JobError> + Send + 'static,
    {
        let permit = match tokio::time::timeout(self.timeout, self.slots.clone().acquire_owned())
            .await
        {
            Ok(Ok(p)) => p,
            _ => {
                metrics::counter!("magtensor_jobs_rejected_total", "job" => job_name, "reason" => "overload").increment(1);
                return Err(JobError::overloaded());
            }
        };
        self.admitted.fetch_add(1, Ordering::Relaxed);
        self.spawn(job_name, permit, job).await
    }

    async fn spawn<T, F>(
        &self,
        job_name: &'static str,
        permit: tokio::sync::OwnedSemaphorePermit,
        job: F,
    ) -> Result<T, JobError>
    where
        T: Send + 'static,
        F: FnOnce(&JobContext) -> Result<T, JobError> + Send + 'static,
    {
        let span = tracing::Span::current();
        let ctx = JobContext {
            limits: self.limits,
            deadline: Some(Instant::now() + self.timeout),
        };
        let (tx, rx) = oneshot::channel();
        self.pool.spawn(move || {
            let _entered = span.enter();
            let result = catch_unwind(AssertUnwindSafe(|| job(&ctx)));
            // The slot is free only when the work is really done, even after a timeout.
            drop(permit);
            let _ = tx.send(result);
        });
        // A job checks its deadline between chunks; the grace covers the last chunk.
        match tokio::time::timeout(self.timeout + Duration::from_secs(1), rx).await {
            Ok(Ok(Ok(result))) => result,
            Ok(Ok(Err(_))) | Ok(Err(_)) => {
                tracing::error!(job = job_name, "job panicked");
                Err(JobError::new(
                    JobErrorKind::Internal,
                    "internal error",
                    "the job failed unexpectedly",
                ))
            }
            Err(_) => Err(JobError::timeout()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Holds add up to the limit and no further, grow, and are given back when dropped; one
    /// past the whole budget is 413 whatever is held; no limit takes everything.
    #[test]
    fn a_budget_holds_what_fits_and_gives_it_back() {
        let b = Budget::new(1_000);
        let mut a = b.hold("a", 600).unwrap();
        assert_eq!(b.held(), 600);
        assert_eq!(b.hold("b", 401).unwrap_err().kind, JobErrorKind::Overloaded);
        let c = b.hold("c", 400).unwrap();
        assert_eq!(b.held(), 1_000);
        drop(c);
        a.grow_to(900).unwrap();
        a.grow_to(500).unwrap();
        assert_eq!((a.bytes(), b.held()), (900, 900));
        assert_eq!(a.grow_to(1_001).unwrap_err().kind, JobErrorKind::TooLarge);
        assert_eq!(b.hold("d", 1_001).unwrap_err().kind, JobErrorKind::TooLarge);
        assert_eq!(b.held(), 900);
        drop(a);
        assert_eq!(b.held(), 0);
        let free = Budget::unlimited();
        let h = free.hold("e", usize::MAX).unwrap();
        assert_eq!(free.held(), 0);
        drop(h);
    }
}
