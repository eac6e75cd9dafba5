//! The one application state, shared by every handler through axum's `State`.

use std::sync::Arc;

use super::config::Config;
use super::store::{self, Store};

/// Everything a handler needs; cheap to clone.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The configuration the service was started with.
    pub config: Arc<Config>,
    /// The database.
    pub store: Store,
    /// The jobs engine (queue, workers, limits).
    pub jobs: crate::service::jobs::Jobs,
}

impl AppState {
    /// Open the store (migrations applied, writer started) and start the retention task if
    /// the configuration asks for one. Needs a Tokio runtime.
    pub async fn start(config: Config) -> anyhow::Result<Self> {
        let store = Store::open(&config.database).await?;
        if let Some(retention) = config.retain_evaluations {
            tokio::spawn(store::retention_task(
                store.clone(),
                retention,
                config.retention_interval,
            ));
        }
        let jobs = crate::service::jobs::Jobs::sqlite(&store, config.jobs.clone());
        Ok(Self {
            config: Arc::new(config),
            store,
            jobs,
        })
    }
}
