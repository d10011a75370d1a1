//! `knitd serve`: the long-running service.

use std::path::PathBuf;
use std::time::Duration;

use crate::daemon::config::{Config, LogFormat};
use crate::daemon::{backends, service};

/// Options of `knitd serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The config file (every option is documented in config/knitd.toml).
    #[arg(long, env = "KNITD_CONFIG", default_value = "/etc/knitd/knitd.toml")]
    pub config: PathBuf,
}

pub fn run(args: Args) -> miette::Result<()> {
    // The config decides the log format, so a config error is reported by miette alone.
    let config = Config::load(&args.config)?;
    super::init_logging(match config.log.format {
        LogFormat::Text => super::LogStyle::Text,
        LogFormat::Json => super::LogStyle::Json,
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("knitd")
        .build()
        .map_err(|e| miette::miette!("cannot start the async runtime: {e}"))?;
    let result = runtime.block_on(async move {
        let backends = backends::builtin(&config)?;
        // Listening before the service is up (its api.addr file says so).
        let stop = super::signals::StopSignals::listen()?;
        let svc = service::start(config, backends).await?;
        stop.wait().await;
        tracing::info!("stop requested");
        svc.stop().await;
        Ok::<(), miette::Report>(())
    });
    // Planning threads cannot be interrupted; their jobs are planned again at the next start.
    runtime.shutdown_timeout(Duration::from_secs(2));
    result
}
