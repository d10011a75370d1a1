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
    let config = Config::load(&args.config)?;
    let runtime = runtime(config.log.format)?;
    let _json_logs = json_logs_here(config.log.format);
    let result = runtime.block_on(async move {
        let svc = service::start(config, backends::builtin()).await?;
        wait_for_stop_signal().await?;
        tracing::info!("stop requested");
        svc.stop().await;
        Ok::<(), miette::Report>(())
    });
    // Planning threads cannot be interrupted; their jobs are planned again at the next start.
    runtime.shutdown_timeout(Duration::from_secs(2));
    result
}

/// The tokio runtime. With `log.format = "json"`, every runtime thread logs JSON (the binary's
/// global subscriber, set before the config is read, is the text one).
fn runtime(format: LogFormat) -> miette::Result<tokio::runtime::Runtime> {
    let mut builder = tokio::runtime::Builder::new_multi_thread();
    builder.enable_all().thread_name("knitd");
    if format == LogFormat::Json {
        builder.on_thread_start(|| {
            // The guard would restore the text subscriber when dropped; the thread keeps JSON
            // for its whole life.
            std::mem::forget(json_logs_here(LogFormat::Json));
        });
    }
    builder
        .build()
        .map_err(|e| miette::miette!("cannot start the async runtime: {e}"))
}

fn json_logs_here(format: LogFormat) -> Option<tracing::dispatcher::DefaultGuard> {
    if format != LogFormat::Json {
        return None;
    }
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let subscriber = tracing_subscriber::fmt()
        .json()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .finish();
    Some(tracing::dispatcher::set_default(&tracing::Dispatch::new(
        subscriber,
    )))
}

async fn wait_for_stop_signal() -> miette::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate())
        .map_err(|e| miette::miette!("cannot install the SIGTERM handler: {e}"))?;
    let mut int = signal(SignalKind::interrupt())
        .map_err(|e| miette::miette!("cannot install the SIGINT handler: {e}"))?;
    tokio::select! {
        _ = term.recv() => {}
        _ = int.recv() => {}
    }
    Ok(())
}
