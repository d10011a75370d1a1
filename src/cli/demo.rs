//! `knitd demo`: the whole service end to end on the bundled default design — daemon with a
//! config in a folder, mock machine on a pseudo-terminal, inbox → plan → knit → DAT on a share.
//! With `--console` the daemon stays up afterwards for the operator console.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::daemon::config::Config;
use crate::daemon::store::{Job, JobState};
use crate::daemon::{backends, fsutil, service, RunningService};

/// Options of `knitd demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder for the demo's config, inbox, state, outputs and share (default: a new
    /// temporary folder, kept afterwards so you can look at it).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Design folder to drop into the inbox.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/default"))]
    pub design: PathBuf,
    /// Give up after this many seconds (at most a year).
    #[arg(long, default_value_t = 600.0, value_parser = super::parse_seconds)]
    pub timeout: f64,
    /// Keep the daemon running after the demo, with the operator console (a web page) at the
    /// printed address, until Ctrl-C. Adds a mock machine at a person's pace and one knitted
    /// by hand (assist mode) to try the console with.
    #[arg(long)]
    pub console: bool,
}

/// The machines `--console` adds to [`DEMO_CONFIG`].
pub const CONSOLE_MACHINES: &str = r#"
[[machine]]
name = "mock-slow"
profile = "kh868"
port = "mock"
# A carriage at a person's pace: time to pause, go back and watch the map.
mock_speed = 150.0

[[machine]]
name = "hand"
profile = "kh868"
# Assist mode: knitted by hand, one `step` per pass.
port = "assist"
"#;

/// Knitting sessions the demo starts before giving up on an interrupted job.
const MAX_KNIT_ATTEMPTS: u32 = 5;

/// The demo's config: everything inside the demo folder, the API on a free loopback port.
pub const DEMO_CONFIG: &str = r#"# knitd demo configuration (see config/knitd.toml for every option)
[paths]
inbox = "inbox"
state = "state"
output = "output"
failed = "failed"

[inbox]
watch = "notify"
poll_seconds = 0.2
settle_seconds = 1.0

[share]
dir = "share"
retry_initial_seconds = 0.5

[api]
listen = "127.0.0.1:0"

[[machine]]
name = "mock"
profile = "kh868"
port = "mock"
# A fast carriage, so the demo does not take as long as real knitting.
mock_speed = 2000.0
"#;

pub fn run(args: Args) -> miette::Result<()> {
    if !args.design.join("design.toml").is_file() {
        return Err(miette::miette!(
            help = "pass a design folder with --design <folder>",
            "no design at {} (expected a design.toml there)",
            args.design.display()
        ));
    }
    let dir = match &args.dir {
        Some(d) => {
            std::fs::create_dir_all(d)
                .map_err(|e| miette::miette!("cannot create {}: {e}", d.display()))?;
            d.clone()
        }
        None => tempfile::Builder::new()
            .prefix("knitd-demo-")
            .tempdir()
            .map_err(|e| miette::miette!("cannot create a temporary folder: {e}"))?
            .keep(),
    };
    let dir = std::path::absolute(&dir).unwrap_or(dir);
    let config_path = dir.join("knitd.toml");
    let config_text = if args.console {
        format!("{DEMO_CONFIG}{CONSOLE_MACHINES}")
    } else {
        DEMO_CONFIG.to_string()
    };
    crate::atomic::write_atomic(&config_path, config_text.as_bytes())
        .map_err(|e| miette::miette!("cannot write {}: {e}", config_path.display()))?;
    let config = Config::load(&config_path)?;
    if let Some(share) = &config.share.dir {
        // The demo's share is a plain folder (a real share is mounted, never created).
        std::fs::create_dir_all(share)
            .map_err(|e| miette::miette!("cannot create {}: {e}", share.display()))?;
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| miette::miette!("cannot start the async runtime: {e}"))?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout.max(1.0));
    let result = runtime.block_on(async {
        let backends = backends::builtin(&config)?;
        let svc = service::start(config, backends).await?;
        if args.console {
            println!(
                "  console       http://{}/ (open it in a browser)",
                svc.addr
            );
        }
        let outcome = drive(&svc, &args.design, &dir, deadline).await;
        if args.console && outcome.is_ok() {
            // Listen before saying so: a Ctrl-C right after the line must stop the demo
            // cleanly, not kill it with the default action.
            match super::signals::StopSignals::listen() {
                Ok(stop) => {
                    println!(
                        "knitd keeps running for the console at http://{}/ — press Ctrl-C to stop",
                        svc.addr
                    );
                    stop.wait().await;
                }
                // The service still stops in order, and the reason is the demo's outcome.
                Err(e) => {
                    svc.stop().await;
                    return Err(e);
                }
            }
        }
        svc.stop().await;
        outcome
    });
    runtime.shutdown_timeout(Duration::from_secs(2));
    result
}

async fn drive(
    svc: &RunningService,
    design: &Path,
    dir: &Path,
    deadline: Instant,
) -> miette::Result<()> {
    println!("knitd demo in {}", dir.display());
    println!("  config        {}", dir.join("knitd.toml").display());
    println!(
        "  control API   http://{} (try `knitd ctl --config {} status`)",
        svc.addr,
        dir.join("knitd.toml").display()
    );
    let name = design
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "default".into());
    let inbox = &svc.config.paths.inbox;
    // A demo folder used before keeps its old jobs: only a job created by this run counts.
    let old: Vec<String> = svc.store.jobs()?.into_iter().map(|j| j.id).collect();
    // Copy under a hidden name, then rename: the inbox never shows half a design.
    let staging = inbox.join(format!(".{name}.copying"));
    fsutil::copy_dir(design, &staging)
        .map_err(|e| miette::miette!("cannot copy {} into the inbox: {e}", design.display()))?;
    std::fs::write(staging.join(crate::daemon::inbox::READY_MARKER), b"")
        .map_err(|e| miette::miette!("cannot write the .ready marker: {e}"))?;
    crate::atomic::rename_durable(&staging, &inbox.join(&name))
        .map_err(|e| miette::miette!("cannot drop the design into the inbox: {e}"))?;
    println!(
        "  dropped       {} → {}",
        design.display(),
        inbox.join(&name).display()
    );

    let job = wait_job(svc, deadline, |jobs| {
        jobs.iter()
            .find(|j| {
                j.name == name
                    && !old.contains(&j.id)
                    && matches!(j.state, JobState::Planned | JobState::Failed)
            })
            .cloned()
    })
    .await?;
    if job.state == JobState::Failed {
        let error_txt = job.failed_dir.as_ref().map(|d| d.join("error.txt"));
        let text = error_txt
            .as_ref()
            .and_then(|p| std::fs::read_to_string(p).ok())
            .unwrap_or_default();
        return Err(miette::miette!(
            help = "see the error.txt above; the design is in the failed folder",
            "planning failed for job {}\n{text}",
            job.id
        ));
    }
    println!("  job           {}", job.id);
    println!("  plan folder   {}", job.out_dir.display());
    for o in &job.outputs {
        println!("    {}", o.display());
    }
    for s in &job.stages {
        println!("    stage {:12} {:8.3} s", s.stage, s.seconds);
    }

    let id = job.id.clone();
    let mut knitted = job;
    // A session that stops early (the simulated carriage stalled) is resumed at its saved
    // course, as an operator would; a few tries, then the demo reports the reason.
    for attempt in 1..=MAX_KNIT_ATTEMPTS {
        svc.hub.start(&id, "mock", true)?;
        knitted = wait_job(svc, deadline, |jobs| {
            jobs.iter()
                .find(|j| {
                    j.id == id
                        && matches!(
                            j.state,
                            JobState::Done | JobState::Interrupted | JobState::Cancelled
                        )
                })
                .cloned()
        })
        .await?;
        if knitted.state != JobState::Interrupted || attempt == MAX_KNIT_ATTEMPTS {
            break;
        }
        println!(
            "  interrupted   {} — resuming at the saved course",
            knitted.error.as_deref().unwrap_or("knitting stopped")
        );
    }
    if knitted.state != JobState::Done {
        return Err(miette::miette!(
            "knitting on the mock machine ended {}: {}",
            knitted.state,
            knitted.error.unwrap_or_default()
        ));
    }
    println!(
        "  knitted       on the mock machine (pseudo-terminal), last pass {} (course {})",
        knitted.cursor_pass.map_or("-".into(), |p| p.to_string()),
        knitted.cursor_course.map_or("-".into(), |c| c.to_string())
    );

    if knitted.dat.is_some() {
        loop {
            let deliveries = svc.store.deliveries_of(&id)?;
            if let Some(d) = deliveries.iter().find(|d| d.delivered) {
                let on_share = svc
                    .config
                    .share
                    .dir
                    .as_ref()
                    .map(|s| s.join(&d.file_name))
                    .unwrap_or_default();
                println!(
                    "  DAT on share  {} ({} bytes, CRC-64 {})",
                    on_share.display(),
                    d.size,
                    d.checksum
                );
                break;
            }
            if Instant::now() >= deadline {
                return Err(miette::miette!(
                    "the DAT file did not reach the share in time"
                ));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    } else {
        println!("  DAT           none (the design does not target a Shima machine)");
    }
    println!("  job store     {}", svc.config.store_path().display());
    Ok(())
}

async fn wait_job(
    svc: &RunningService,
    deadline: Instant,
    pick: impl Fn(&[Job]) -> Option<Job>,
) -> miette::Result<Job> {
    loop {
        if let Some(job) = pick(&svc.store.jobs()?) {
            return Ok(job);
        }
        if Instant::now() >= deadline {
            return Err(miette::miette!("the demo timed out"));
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
