//! Service tasks under supervision. Every long-running task of a service runs under the
//! [`Supervisor`]: a panic is caught and logged with its message, counted, and the task restarted
//! after a backoff (100 ms, doubling to 5 s, back to 100 ms once a run has lasted 10 s); a task that
//! returns while the server is not shutting down is restarted the same way. Short-lived children (a
//! TCP client's connection, a ground station's command worker) are watched, not restarted: their
//! panic ends them alone and is counted. Each task's state reaches `/api/v1/health` and
//! `/metrics` (`mluas_task_up`, `mluas_task_restarts_total`, `mluas_task_panics_total`).
//!
//! What is fatal is decided in [`crate::serve`]: the simulation loop's thread, which no supervisor
//! can restart without losing the run.

use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use mluas_protocol::api::TaskHealth;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeLabelSet, EncodeMetric};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

/// First wait before a restart.
const BACKOFF_MIN: Duration = Duration::from_millis(100);
/// Longest wait before a restart.
const BACKOFF_MAX: Duration = Duration::from_secs(5);
/// A run this long resets the backoff.
const HEALTHY_RUN: Duration = Duration::from_secs(10);

/// One supervised task's record.
#[derive(Debug)]
struct Task {
    name: String,
    /// Restarted when it ends (false: a watched child).
    restarts_when_done: bool,
    up: AtomicBool,
    restarts: AtomicU64,
    panics: AtomicU64,
    last_failure: Mutex<Option<String>>,
}

/// The supervisor: cheap to clone, shared by every service.
#[derive(Clone)]
pub struct Supervisor {
    tasks: Arc<Mutex<Vec<Arc<Task>>>>,
    /// Children watched, by kind: how many panicked.
    child_panics: Arc<Mutex<Vec<(&'static str, u64)>>>,
    handles: Arc<Mutex<Vec<JoinHandle<()>>>>,
    shutdown: CancellationToken,
}

/// The text of a panic's payload.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".into()
    }
}

impl Supervisor {
    /// A supervisor whose tasks stop with `shutdown`.
    pub fn new(shutdown: CancellationToken) -> Self {
        Self { tasks: Arc::default(), child_panics: Arc::default(), handles: Arc::default(), shutdown }
    }

    /// The shutdown token the tasks stop on.
    pub fn shutdown(&self) -> &CancellationToken {
        &self.shutdown
    }

    /// Runs the task `make` builds, and again whenever it panics or ends before shutdown.
    pub fn spawn<F, Fut>(&self, name: impl Into<String>, make: F)
    where
        F: Fn() -> Fut + Send + 'static,
        Fut: Future<Output = ()> + Send + 'static,
    {
        let task = Arc::new(Task {
            name: name.into(),
            restarts_when_done: true,
            up: AtomicBool::new(true),
            restarts: AtomicU64::new(0),
            panics: AtomicU64::new(0),
            last_failure: Mutex::new(None),
        });
        self.tasks.lock().unwrap_or_else(PoisonError::into_inner).push(task.clone());
        let shutdown = self.shutdown.clone();
        let handle = tokio::spawn(async move {
            let mut backoff = BACKOFF_MIN;
            loop {
                task.up.store(true, Ordering::Relaxed);
                let started = Instant::now();
                let result = tokio::spawn(make()).await;
                task.up.store(false, Ordering::Relaxed);
                if shutdown.is_cancelled() {
                    return;
                }
                let failure = match result {
                    Ok(()) => "returned before shutdown".to_string(),
                    Err(e) if e.is_panic() => {
                        task.panics.fetch_add(1, Ordering::Relaxed);
                        format!("panicked: {}", panic_text(e.into_panic().as_ref()))
                    }
                    Err(_) => return, // cancelled: the runtime is going away
                };
                if started.elapsed() >= HEALTHY_RUN {
                    backoff = BACKOFF_MIN;
                }
                tracing::error!(task = %task.name, %failure, restart_in = ?backoff, "service task failed; restarting");
                *task.last_failure.lock().unwrap_or_else(PoisonError::into_inner) = Some(failure);
                tokio::select! {
                    () = tokio::time::sleep(backoff) => {}
                    () = shutdown.cancelled() => return,
                }
                task.restarts.fetch_add(1, Ordering::Relaxed);
                backoff = (backoff * 2).min(BACKOFF_MAX);
            }
        });
        self.handles.lock().unwrap_or_else(PoisonError::into_inner).push(handle);
    }

    /// Runs a short-lived child of kind `kind` once; a panic ends it alone, logged and counted.
    pub fn watch<Fut>(&self, kind: &'static str, fut: Fut)
    where
        Fut: Future<Output = ()> + Send + 'static,
    {
        let panics = self.child_panics.clone();
        tokio::spawn(async move {
            if let Err(e) = tokio::spawn(fut).await
                && e.is_panic()
            {
                let text = panic_text(e.into_panic().as_ref());
                tracing::error!(kind, panic = %text, "a service child panicked; it alone ended");
                let mut p = panics.lock().unwrap_or_else(PoisonError::into_inner);
                match p.iter_mut().find(|(k, _)| *k == kind) {
                    Some((_, n)) => *n += 1,
                    None => p.push((kind, 1)),
                }
            }
        });
    }

    /// Every supervised task's state, in start order.
    pub fn health(&self) -> Vec<TaskHealth> {
        let tasks = self.tasks.lock().unwrap_or_else(PoisonError::into_inner);
        tasks
            .iter()
            .filter(|t| t.restarts_when_done)
            .map(|t| TaskHealth {
                name: t.name.clone(),
                up: t.up.load(Ordering::Relaxed),
                restarts: t.restarts.load(Ordering::Relaxed),
                panics: t.panics.load(Ordering::Relaxed),
                last_failure: t.last_failure.lock().unwrap_or_else(PoisonError::into_inner).clone(),
            })
            .collect()
    }

    /// Waits (at most `timeout`) for the tasks to stop; the shutdown token must be cancelled.
    pub async fn join(&self, timeout: Duration) {
        let handles: Vec<_> =
            std::mem::take(&mut *self.handles.lock().unwrap_or_else(PoisonError::into_inner));
        if tokio::time::timeout(timeout, futures_util::future::join_all(handles)).await.is_err() {
            tracing::warn!("service tasks still running after {timeout:?}");
        }
    }

    /// The supervisor's metric source.
    pub fn collector(&self) -> Box<dyn Collector> {
        Box::new(TaskCollector(self.clone()))
    }
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct TaskLabel {
    task: String,
}

struct TaskCollector(Supervisor);

impl std::fmt::Debug for TaskCollector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TaskCollector")
    }
}

impl Collector for TaskCollector {
    fn encode(&self, mut e: DescriptorEncoder) -> std::fmt::Result {
        // Families made afresh from the readings at each scrape.
        let up = Family::<TaskLabel, Gauge>::default();
        let restarts = Family::<TaskLabel, Counter>::default();
        let panics = Family::<TaskLabel, Counter>::default();
        for t in self.0.health() {
            let label = TaskLabel { task: t.name };
            up.get_or_create(&label).set(i64::from(t.up));
            restarts.get_or_create(&label).inc_by(t.restarts);
            panics.get_or_create(&label).inc_by(t.panics);
        }
        for (kind, n) in self.0.child_panics.lock().unwrap_or_else(PoisonError::into_inner).iter() {
            panics.get_or_create(&TaskLabel { task: (*kind).to_string() }).inc_by(*n);
        }
        up.encode(e.encode_descriptor(
            "task_up",
            "1 while the service task runs",
            None,
            up.metric_type(),
        )?)?;
        restarts.encode(e.encode_descriptor(
            "task_restarts",
            "Restarts of the service task after a panic or an early end",
            None,
            restarts.metric_type(),
        )?)?;
        panics.encode(e.encode_descriptor(
            "task_panics",
            "Panics of the service task",
            None,
            panics.metric_type(),
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_panicking_task_is_counted_and_restarted_and_a_child_panics_alone() {
        let shutdown = CancellationToken::new();
        let sup = Supervisor::new(shutdown.clone());
        let runs = Arc::new(AtomicU64::new(0));
        let r = runs.clone();
        sup.spawn("flaky", move || {
            let r = r.clone();
            async move {
                if r.fetch_add(1, Ordering::SeqCst) < 2 {
                    panic!("boom {}", r.load(Ordering::SeqCst));
                }
                std::future::pending::<()>().await;
            }
        });
        sup.watch("child", async { panic!("a child's panic") });
        let until = Instant::now() + Duration::from_secs(5);
        while runs.load(Ordering::SeqCst) < 3 && Instant::now() < until {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        let h = sup.health();
        assert_eq!(h.len(), 1);
        assert_eq!((h[0].up, h[0].restarts, h[0].panics), (true, 2, 2), "{h:?}");
        assert!(h[0].last_failure.as_deref().is_some_and(|f| f.contains("boom")), "{h:?}");
        let mut text = String::new();
        let mut reg = prometheus_client::registry::Registry::with_prefix("mluas");
        reg.register_collector(sup.collector());
        prometheus_client::encoding::text::encode(&mut text, &reg).unwrap();
        assert!(text.contains("mluas_task_panics_total{task=\"flaky\"} 2"), "{text}");
        assert!(text.contains("mluas_task_panics_total{task=\"child\"} 1"), "{text}");
        shutdown.cancel();
        sup.join(Duration::from_secs(1)).await;
    }
}
