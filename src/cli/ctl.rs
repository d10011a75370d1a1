//! `knitd ctl`: drive a running `knitd serve` through its HTTP API.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::Subcommand;
use serde::Serialize;

use crate::daemon::api::{JobDetail, KnitBody, StatusView};
use crate::daemon::client::{parse_sse, ApiClient};
use crate::daemon::config::Config;
use crate::daemon::knitting::MachineView;
use crate::daemon::store::{Job, JobState};
use crate::daemon::DaemonError;
use crate::machine::control::OperatorCommand;

/// Options of `knitd ctl`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// API address (`127.0.0.1:7878` or `http://host:port`); default: the config's
    /// [api] listen.
    #[arg(long, env = "KNITD_URL")]
    pub url: Option<String>,
    /// Read the address and token from this config file.
    #[arg(long, env = "KNITD_CONFIG")]
    pub config: Option<PathBuf>,
    /// Bearer token (default: the config's [api] token).
    #[arg(long, env = "KNITD_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Print the API's JSON instead of text.
    #[arg(long, global = true)]
    pub json: bool,
    #[command(subcommand)]
    pub command: CtlCommand,
}

#[derive(Debug, Subcommand)]
pub enum CtlCommand {
    /// Job counts, DAT backlog, machines.
    Status,
    /// Every job.
    Jobs,
    /// One job in detail (state, progress, cursor, error, report, deliveries).
    Job { id: String },
    /// Start knitting a planned (or interrupted) job on a machine.
    Knit {
        id: String,
        #[arg(long)]
        machine: String,
        /// Resume at the saved course without asking for confirmation.
        #[arg(long)]
        auto_confirm: bool,
    },
    /// Machines and their link state.
    Machines,
    /// Pause after the current pass.
    Pause { id: String },
    /// Continue after a pause (or restart an interrupted job at its saved course).
    Resume { id: String },
    /// Go back N courses and knit them again.
    Back { id: String, courses: u32 },
    /// Continue at a knitting-map course.
    Jump { id: String, course: u32 },
    /// Assist mode: the current course is done, show the next. Serial mode: the operator did
    /// what the session asked (power cycle, final blank pass).
    Step { id: String },
    /// A late pass was ripped back: knit it again (in the plan's direction).
    Reknit { id: String },
    /// A late pass: keep it as knitted and go on.
    Keep { id: String },
    /// Confirm resuming at the saved course.
    Confirm { id: String },
    /// Abort the job.
    Cancel { id: String },
    /// Follow the live event stream (one JSON object per line with --json).
    Events {
        /// Only this job's events.
        #[arg(long)]
        job: Option<String>,
    },
    /// Wait until a job reaches one of the given states (exit 1 on timeout).
    Wait {
        id: String,
        /// States to wait for, comma-separated (e.g. planned,failed).
        #[arg(long = "for", value_delimiter = ',', required = true)]
        states: Vec<String>,
        /// Give up after this many seconds (at most a year).
        #[arg(long, default_value_t = 600.0, value_parser = super::parse_seconds)]
        timeout: f64,
    },
}

pub fn run(args: Args) -> miette::Result<()> {
    let client = client_for(&args)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| miette::miette!("cannot start the async runtime: {e}"))?;
    runtime.block_on(execute(&client, args.command, args.json))?;
    Ok(())
}

fn client_for(args: &Args) -> miette::Result<ApiClient> {
    let config = args.config.as_deref().map(Config::load).transpose()?;
    let addr = match &args.url {
        Some(url) => parse_addr(url)?,
        None => match &config {
            // Port 0 in the config: the service wrote the port it got.
            Some(c) if c.api.listen.port() == 0 => {
                let file = c.api_addr_file();
                let text = std::fs::read_to_string(&file).map_err(|e| {
                    miette::miette!(
                        help = "start `knitd serve` with this config first",
                        "cannot read the API address from {}: {e}",
                        file.display()
                    )
                })?;
                parse_addr(text.trim())?
            }
            Some(c) => c.api.listen,
            None => crate::daemon::config::ApiConfig::default().listen,
        },
    };
    let token = args
        .token
        .clone()
        .or_else(|| config.and_then(|c| c.api.token));
    Ok(ApiClient::new(addr, token))
}

fn parse_addr(url: &str) -> miette::Result<SocketAddr> {
    let hostport = url
        .strip_prefix("http://")
        .unwrap_or(url)
        .trim_end_matches('/');
    use std::net::ToSocketAddrs;
    hostport
        .to_socket_addrs()
        .ok()
        .and_then(|mut addrs| addrs.next())
        .ok_or_else(|| {
            miette::miette!(
                help = "use host:port, e.g. 127.0.0.1:7878 (https is not supported; use a loopback address or a tunnel)",
                "cannot understand the API address {url:?}"
            )
        })
}

fn print_json(value: &impl Serialize) {
    println!(
        "{}",
        serde_json::to_string_pretty(value).unwrap_or_else(|_| "null".into())
    );
}

async fn execute(client: &ApiClient, command: CtlCommand, json: bool) -> Result<(), DaemonError> {
    let op = |id: &str, cmd: OperatorCommand| (id.to_string(), cmd);
    let operator = match &command {
        CtlCommand::Pause { id } => Some(op(id, OperatorCommand::Pause)),
        CtlCommand::Resume { id } => Some(op(id, OperatorCommand::Resume)),
        CtlCommand::Back { id, courses } => {
            Some(op(id, OperatorCommand::Back { courses: *courses }))
        }
        CtlCommand::Jump { id, course } => Some(op(id, OperatorCommand::Jump { course: *course })),
        CtlCommand::Step { id } => Some(op(id, OperatorCommand::Step)),
        CtlCommand::Reknit { id } => Some(op(id, OperatorCommand::Reknit)),
        CtlCommand::Keep { id } => Some(op(id, OperatorCommand::KeepPass)),
        CtlCommand::Confirm { id } => Some(op(id, OperatorCommand::ConfirmResume)),
        CtlCommand::Cancel { id } => Some(op(id, OperatorCommand::Cancel)),
        _ => None,
    };
    if let Some((id, cmd)) = operator {
        let job: Job = client
            .request("POST", &format!("/v1/jobs/{id}/command"), Some(&cmd))
            .await?;
        if json {
            print_json(&job);
        } else {
            println!("{}: sent; job is {}", job.id, job.state);
        }
        return Ok(());
    }
    match command {
        CtlCommand::Status => {
            let status: StatusView = client.get("/v1/status").await?;
            if json {
                print_json(&status);
            } else {
                print_status(&status);
            }
        }
        CtlCommand::Jobs => {
            let jobs = all_jobs(client).await?;
            if json {
                print_json(&jobs);
            } else {
                print_jobs(&jobs);
            }
        }
        CtlCommand::Job { id } => {
            let detail: JobDetail = client.get(&format!("/v1/jobs/{id}")).await?;
            if json {
                print_json(&detail);
            } else {
                print_job(&detail);
            }
        }
        CtlCommand::Knit {
            id,
            machine,
            auto_confirm,
        } => {
            let body = KnitBody {
                machine,
                auto_confirm,
            };
            let job: Job = client
                .request("POST", &format!("/v1/jobs/{id}/knit"), Some(&body))
                .await?;
            if json {
                print_json(&job);
            } else {
                println!(
                    "{}: knitting on {}",
                    job.id,
                    job.machine.as_deref().unwrap_or("?")
                );
            }
        }
        CtlCommand::Machines => {
            let machines: Vec<MachineView> = client.get("/v1/machines").await?;
            if json {
                print_json(&machines);
            } else {
                print_machines(&machines);
            }
        }
        CtlCommand::Events { job } => {
            let path = match job {
                Some(job) => format!("/v1/events?job={job}"),
                None => "/v1/events".to_string(),
            };
            let mut stream = client.stream(&path).await?;
            let mut buffer = String::new();
            while let Some(chunk) = stream.next_chunk().await? {
                for (name, data) in parse_sse(&mut buffer, &String::from_utf8_lossy(&chunk)) {
                    if json {
                        println!("{data}");
                    } else {
                        println!("{name}: {data}");
                    }
                }
            }
        }
        CtlCommand::Wait {
            id,
            states,
            timeout,
        } => wait(client, &id, &states, timeout, json).await?,
        _ => unreachable!("operator commands handled above"),
    }
    Ok(())
}

/// Every job, page by page (the API answers at most a page per request).
async fn all_jobs(client: &ApiClient) -> Result<Vec<Job>, DaemonError> {
    let page = crate::daemon::api::MAX_PAGE;
    let mut jobs: Vec<Job> = Vec::new();
    loop {
        let batch: Vec<Job> = client
            .get(&format!("/v1/jobs?offset={}&limit={page}", jobs.len()))
            .await?;
        let last = (batch.len() as u64) < page;
        jobs.extend(batch);
        if last {
            return Ok(jobs);
        }
    }
}

async fn wait(
    client: &ApiClient,
    id: &str,
    states: &[String],
    timeout: f64,
    json: bool,
) -> Result<(), DaemonError> {
    let wanted: Vec<JobState> = states
        .iter()
        .map(|s| {
            JobState::parse(s.trim()).ok_or_else(|| DaemonError::Client {
                message: format!("unknown job state {s:?}"),
            })
        })
        .collect::<Result<_, _>>()?;
    let deadline = Instant::now() + Duration::from_secs_f64(timeout.max(0.0));
    loop {
        let job: Job = client.get(&format!("/v1/jobs/{id}")).await?;
        if wanted.contains(&job.state) {
            if json {
                print_json(&job);
            } else {
                println!("{}: {}", job.id, job.state);
            }
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(DaemonError::Client {
                message: format!("job {id} is still {} after {timeout} s", job.state),
            });
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

fn print_status(s: &StatusView) {
    println!("knitd {}", s.version);
    if s.jobs.is_empty() {
        println!("jobs: none");
    } else {
        let parts: Vec<String> = s.jobs.iter().map(|(k, v)| format!("{v} {k}")).collect();
        println!("jobs: {}", parts.join(", "));
    }
    println!("DAT files waiting for the share: {}", s.spool_backlog.len());
    for d in &s.spool_backlog {
        println!(
            "  {} ({} bytes, {} attempts){}",
            d.file_name,
            d.size,
            d.attempts,
            d.last_error
                .as_deref()
                .map(|e| format!(": {e}"))
                .unwrap_or_default()
        );
    }
    print_machines(&s.machines);
}

fn print_machines(machines: &[MachineView]) {
    if machines.is_empty() {
        println!("machines: none configured");
    }
    for m in machines {
        let link = serde_json::to_value(m.link)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        println!(
            "machine {} ({}, {}): {link}{}{}",
            m.name,
            m.profile,
            m.port,
            m.job
                .as_deref()
                .map(|j| format!(", job {j}"))
                .unwrap_or_default(),
            if m.detail.is_empty() {
                String::new()
            } else {
                format!(" — {}", m.detail)
            }
        );
    }
}

fn progress_text(job: &Job) -> String {
    match &job.stage {
        Some(stage) if job.stage_total > 0 => {
            format!("{stage} {}/{}", job.stage_done, job.stage_total)
        }
        Some(stage) => stage.clone(),
        None => match (job.cursor_pass, job.cursor_course) {
            (Some(p), Some(c)) => format!("pass {p} (course {c})"),
            (Some(p), None) => format!("pass {p}"),
            _ => String::new(),
        },
    }
}

fn print_jobs(jobs: &[Job]) {
    if jobs.is_empty() {
        println!("no jobs");
        return;
    }
    let width = jobs.iter().map(|j| j.id.len()).max().unwrap_or(2).max(2);
    println!(
        "{:width$}  {:11}  {:10}  PROGRESS",
        "ID", "STATE", "MACHINE"
    );
    for j in jobs {
        println!(
            "{:width$}  {:11}  {:10}  {}",
            j.id,
            j.state.as_str(),
            j.machine.as_deref().unwrap_or("-"),
            progress_text(j)
        );
    }
}

fn print_job(d: &JobDetail) {
    let j = &d.job;
    println!("job {} ({})", j.id, j.name);
    println!("state: {}", j.state);
    println!("created: {}   updated: {}", j.created_at, j.updated_at);
    let progress = progress_text(j);
    if !progress.is_empty() {
        println!("progress: {progress}");
    }
    for s in &j.stages {
        println!("  stage {} took {:.2} s", s.stage, s.seconds);
    }
    if let Some(m) = &j.machine {
        println!("machine: {m}");
    }
    if let Some(e) = &j.error {
        println!("error: {e}");
    }
    if let Some(h) = &j.error_help {
        println!("help: {h}");
    }
    if let Some(f) = &j.failed_dir {
        println!("design moved to: {} (in the failed folder)", f.display());
    }
    println!("outputs: {} (in the output folder)", j.out_dir.display());
    for o in &j.outputs {
        println!("  {}", o.display());
    }
    for del in &d.deliveries {
        println!(
            "DAT {}: {}",
            del.file_name,
            if del.delivered {
                format!(
                    "on the share since {}",
                    del.delivered_at.as_deref().unwrap_or("?")
                )
            } else {
                format!(
                    "waiting in the spool ({} attempts{})",
                    del.attempts,
                    del.last_error
                        .as_deref()
                        .map(|e| format!(", last error: {e}"))
                        .unwrap_or_default()
                )
            }
        );
    }
}
