//! Integration tests: the operator console in a real browser.
//!
//! Debian's headless Chromium, driven through `chromedriver` (W3C WebDriver), loads the page
//! that `knitd serve` serves at `/` and is used like an operator would: against the real
//! pipeline's plan of `examples/default`, the Brother driver and the mock machine (`knitd mock`
//! on a pseudo-terminal, so it can be unplugged) and a machine in assist mode. A missing browser
//! fails these tests. Screenshots go to `target/console/`.

mod webdriver;

use std::fs;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::Signal;
use serde_json::{json, Value};

use crate::daemon::proc_util::{state_of, Serve};
use webdriver::{free_port, http, Browser};

/// Generous bound for "eventually" (a loaded 2-core CI machine); never a speed measurement.
const PATIENCE: Duration = Duration::from_secs(90);

/// Waits until `probe` gives a value; on timeout fails with `what` and the page's text.
fn wait<T>(browser: &Browser, what: &str, mut probe: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + PATIENCE;
    loop {
        if let Some(v) = probe() {
            return v;
        }
        if Instant::now() >= deadline {
            let page = browser.text("body").unwrap_or_default();
            let page: String = page.split_whitespace().collect::<Vec<_>>().join(" ");
            panic!("timed out waiting for {what}; the page says: {page}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Waits until `probe` gives a value (no browser involved).
fn eventually<T>(what: &str, mut probe: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + PATIENCE;
    loop {
        if let Some(v) = probe() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Where the screenshots go: `target/console/`.
fn artefacts() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap_or(Path::new("target"))
        .join("console")
}

fn screenshot(browser: &Browser, name: &str, width: u32, height: u32) -> PathBuf {
    let (w, h) = browser.set_viewport(width, height);
    assert_eq!((w, h), (width, height), "the browser's viewport");
    // Let the layout settle (the map scrolls to the highlighted course on resize).
    std::thread::sleep(Duration::from_millis(400));
    let path = artefacts().join(format!("{name}-{w}x{h}.png"));
    browser.screenshot(&path);
    eprintln!("screenshot: {}", path.display());
    path
}

/// A config with the API on `port`, the share, and `machines`.
fn write_config(dir: &Path, port: u16, extra: &str, machines: &str) -> PathBuf {
    let path = dir.join("knitd.toml");
    fs::create_dir_all(dir.join("share")).unwrap();
    let text = format!(
        "[paths]\ninbox = \"inbox\"\nstate = \"state\"\noutput = \"output\"\nfailed = \"failed\"\n\
         [inbox]\npoll_seconds = 0.1\nsettle_seconds = 3.0\n\
         [share]\ndir = \"share\"\nretry_initial_seconds = 0.1\nretry_max_seconds = 0.5\n\
         [api]\nlisten = \"127.0.0.1:{port}\"\n{extra}\n{machines}"
    );
    fs::write(&path, text).unwrap();
    path
}

/// Drops `examples/default` into the inbox under `name` (hidden copy, marker, rename).
fn drop_default(inbox: &Path, name: &str) {
    let staging = inbox.join(format!(".{name}.tmp"));
    fs::create_dir_all(inbox).unwrap();
    copy_tree(&crate::util::repo_root().join("examples/default"), &staging);
    fs::write(staging.join(".ready"), "").unwrap();
    fs::rename(&staging, inbox.join(name)).unwrap();
}

fn copy_tree(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for e in fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &to.join(e.file_name()));
        } else {
            fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// `knitd mock` on a pseudo-terminal behind a stable link: the machine at the end of the cable.
struct MockProcess {
    child: Child,
}

impl MockProcess {
    fn plug_in(link: &Path, speed: f64, log: &Path) -> MockProcess {
        let _ = fs::remove_file(link);
        let child = crate::util::knitd()
            .args(["mock", "--speed", &speed.to_string(), "--link"])
            .arg(link)
            .stdout(Stdio::null())
            .stderr(fs::File::create(log).unwrap())
            .spawn()
            .unwrap();
        let deadline = Instant::now() + PATIENCE;
        while !link.exists() {
            assert!(Instant::now() < deadline, "the mock never made {link:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
        MockProcess { child }
    }

    /// Pulls the cable: the mock closes its pseudo-terminal and removes the link.
    fn unplug(mut self) {
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        nix::sys::signal::kill(pid, Signal::SIGTERM).unwrap();
        let _ = self.child.wait();
    }
}

impl Drop for MockProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn job_named<'a>(jobs: &'a [Value], name: &str) -> Option<&'a Value> {
    jobs.iter().find(|j| j["name"] == name)
}

fn machine<'a>(machines: &'a Value, name: &str) -> &'a Value {
    machines
        .as_array()
        .and_then(|ms| ms.iter().find(|m| m["name"] == name))
        .unwrap_or(&Value::Null)
}

/// The first pass of each navigation unit (one course's passes, or a single pass without a
/// course), as the operator counts courses when ripping back.
fn unit_starts(passes: &[Value]) -> Vec<u64> {
    (0..passes.len())
        .filter(|&i| {
            let course = &passes[i]["course"];
            !(i > 0 && !course.is_null() && passes[i - 1]["course"] == *course)
        })
        .map(|i| i as u64)
        .collect()
}

/// The course the console highlights for pass `pass`: its own, or the next course's.
fn course_near(passes: &[Value], pass: u64) -> Option<u64> {
    passes[pass as usize..]
        .iter()
        .chain(passes[..pass as usize].iter().rev())
        .find_map(|p| p["course"].as_u64())
}

fn pass_shown(browser: &Browser) -> Option<u64> {
    browser.attr("#course-number", "data-pass")?.parse().ok()
}

fn highlighted(browser: &Browser) -> Option<(u64, f64)> {
    if !browser.shown("#map-hl") {
        return None;
    }
    let course = browser.attr("#map-hl", "data-course")?.parse().ok()?;
    let top = browser
        .js(
            "return document.getElementById('map-hl').offsetTop;",
            json!([]),
        )
        .as_f64()?;
    Some((course, top))
}

knitd_test!(console_runs_a_job_on_the_mock_machine, |dir| {
    let port = free_port();
    let link = dir.join("kh868");
    let machines = format!(
        "[[machine]]\nname = \"kh868\"\nport = \"{}\"\n[[machine]]\nname = \"hand\"\nport = \"assist\"\n",
        link.display()
    );
    let config = write_config(dir, port, "", &machines);
    // A slow carriage (needles per second), so the job is still running while the operator acts.
    let mock = MockProcess::plug_in(&link, 40.0, &dir.join("mock-0.log"));
    let serve = Serve::start(&config);
    drop_default(&dir.join("inbox"), "vest");
    drop_default(&dir.join("inbox"), "sleeve");
    let jobs = eventually("both designs planned", || {
        let jobs = serve.jobs();
        let planned = jobs.iter().filter(|j| state_of(j) == "planned").count();
        (planned == 2).then_some(jobs)
    });
    let vest = job_named(&jobs, "vest").unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let sleeve = job_named(&jobs, "sleeve").unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let api = SocketAddr::from(([127, 0, 0, 1], port));
    let get = |path: &str| {
        let reply = http(api, "GET", path, &[], None).unwrap();
        assert_eq!(reply.status, 200, "{path}");
        reply.json()
    };

    let browser = Browser::start(1280, 800);
    browser.goto(&format!("http://127.0.0.1:{port}/"));
    for id in [&vest, &sleeve] {
        wait(&browser, "both jobs planned in the queue", || {
            browser
                .shown(&format!("li.job[data-job='{id}'][data-state='planned']"))
                .then_some(())
        });
    }
    // The DAT went to the share; the queue says so.
    wait(&browser, "the DAT delivery state", || {
        browser
            .shown(&format!(
                "li.job[data-job='{vest}'] .dat[data-dat='delivered']"
            ))
            .then_some(())
    });
    screenshot(&browser, "queue", 1280, 800);
    screenshot(&browser, "queue", 800, 480);
    browser.set_viewport(1280, 800);

    // Start the vest on the mock machine from the queue.
    let card = format!("li.job[data-job='{vest}']");
    browser.click(&format!("{card} select option[value='kh868']"));
    browser.click(&format!("{card} button[data-action='knit']"));
    wait(&browser, "the running job on kh868", || {
        browser
            .shown(&format!(
                "#running[data-job='{vest}'][data-machine='kh868']"
            ))
            .then_some(())
    });
    let sheet = get(&format!("/v1/jobs/{vest}/sheet"));
    let passes = sheet["passes"].as_array().unwrap().clone();
    // Knitting: the mock's carriage moves through the cast-on into the courses.
    wait(&browser, "knitting past the cast-on", || {
        (pass_shown(&browser)? >= 4).then_some(())
    });
    let (course, _) = wait(&browser, "the highlighted course", || highlighted(&browser));
    assert_eq!(
        browser.text("#course-number").unwrap().trim(),
        course.to_string()
    );
    assert!(
        browser.shown("#now-entry .needles"),
        "the next instructions"
    );
    screenshot(&browser, "running", 1280, 800);
    screenshot(&browser, "running", 800, 480);
    browser.set_viewport(1280, 800);

    // Pause: the job and the page say paused; the place stops moving.
    browser.click("#btn-pause");
    wait(&browser, "paused on the page", || {
        (browser.text("#job-state")? == "paused").then_some(())
    });
    assert!(browser.shown("#btn-resume") && !browser.shown("#btn-pause"));
    assert_eq!(
        state_of(&get(&format!("/v1/jobs/{vest}"))),
        "paused",
        "the daemon agrees"
    );
    // The line already on the machine is finished, then nothing moves.
    let mut settled = None;
    while settled.is_none() {
        let a = machine(&get("/v1/machines"), "kh868")["position"]["pass"].as_u64();
        std::thread::sleep(Duration::from_secs(4));
        let b = machine(&get("/v1/machines"), "kh868")["position"]["pass"].as_u64();
        if a == b {
            settled = b;
        }
    }
    let before = settled.unwrap();
    wait(&browser, "the page at the paused pass", || {
        (pass_shown(&browser)? == before).then_some(())
    });
    let (course_before, top_before) = highlighted(&browser).unwrap();
    assert_eq!(Some(course_before), course_near(&passes, before));

    // Back two courses (asks first): the highlight moves down the map to two courses earlier.
    let starts = unit_starts(&passes);
    let earlier = starts.partition_point(|&s| s < before);
    assert!(earlier >= 2, "knitted far enough to go back two courses");
    let target = starts[earlier - 2];
    browser.click("#back-more");
    wait(&browser, "back count 2", || {
        (browser.text("#back-count")? == "2").then_some(())
    });
    browser.click("#btn-back");
    wait(&browser, "the confirmation dialog", || {
        browser.shown("#confirm-yes").then_some(())
    });
    assert!(browser
        .text("#confirm-title")
        .unwrap()
        .contains("2 courses"));
    browser.click("#confirm-yes");
    wait(&browser, "the page at two courses back", || {
        (pass_shown(&browser)? == target).then_some(())
    });
    let (course_after, top_after) = wait(&browser, "the highlight moved", || {
        highlighted(&browser).filter(|(c, _)| *c != course_before)
    });
    assert_eq!(Some(course_after), course_near(&passes, target));
    assert!(
        top_after > top_before,
        "earlier courses are lower on the map: {top_before} → {top_after}"
    );
    assert_eq!(
        machine(&get("/v1/machines"), "kh868")["position"]["pass"].as_u64(),
        Some(target)
    );

    // Assist mode: the sleeve on the hand machine, stepped course by course.
    browser.click("#tab-queue");
    let card = format!("li.job[data-job='{sleeve}']");
    wait(&browser, "the sleeve's knit button", || {
        browser
            .shown(&format!("{card} button[data-action='knit']"))
            .then_some(())
    });
    browser.click(&format!("{card} select option[value='hand']"));
    browser.click(&format!("{card} button[data-action='knit']"));
    wait(&browser, "the sleeve in assist mode", || {
        browser
            .shown(&format!(
                "#running[data-job='{sleeve}'][data-assist='yes'] #btn-step"
            ))
            .then_some(())
    });
    wait(&browser, "pass 0 shown", || {
        (pass_shown(&browser)? == 0 && browser.shown("#now-entry .notes")).then_some(())
    });
    browser.click("#btn-step");
    wait(&browser, "pass 1 after a step", || {
        (pass_shown(&browser)? == 1).then_some(())
    });
    // The keyboard shortcut does the same on a desktop.
    browser.press("s");
    wait(&browser, "pass 2 after the S key", || {
        (pass_shown(&browser)? == 2).then_some(())
    });
    assert_eq!(
        machine(&get("/v1/machines"), "hand")["position"]["pass"].as_u64(),
        Some(2)
    );
    // Jump to course 5 (asks first): the page shows that course's first pass.
    let sleeve_passes = get(&format!("/v1/jobs/{sleeve}/sheet"))["passes"]
        .as_array()
        .unwrap()
        .clone();
    let course_5 = sleeve_passes.iter().position(|p| p["course"] == 5).unwrap() as u64;
    browser.type_into("#jump-course", "5");
    browser.click("#btn-jump");
    wait(&browser, "the jump question", || {
        browser.shown("#confirm-yes").then_some(())
    });
    assert!(browser.text("#confirm-title").unwrap().contains("course 5"));
    browser.click("#confirm-yes");
    wait(&browser, "course 5 after the jump", || {
        (pass_shown(&browser)? == course_5
            && browser.text("#course-number")?.trim() == "5"
            && highlighted(&browser)?.0 == 5)
            .then_some(())
    });
    // Cancel asks first; "no" keeps the job.
    browser.click("#btn-cancel");
    wait(&browser, "the cancel question", || {
        browser.shown("#confirm-no").then_some(())
    });
    browser.click("#confirm-no");
    assert_eq!(state_of(&get(&format!("/v1/jobs/{sleeve}"))), "knitting");
    browser.click("#btn-cancel");
    wait(&browser, "the cancel question again", || {
        browser.shown("#confirm-yes").then_some(())
    });
    browser.click("#confirm-yes");
    wait(&browser, "the sleeve cancelled", || {
        (state_of(&get(&format!("/v1/jobs/{sleeve}"))) == "cancelled").then_some(())
    });

    // Back to the vest: resume, and it knits on from the moved place.
    browser.click("#machine-picker [data-machine='kh868']");
    wait(&browser, "the vest again", || {
        browser
            .shown(&format!("#running[data-job='{vest}'] #btn-resume"))
            .then_some(())
    });
    browser.click("#btn-resume");
    wait(&browser, "knitting again on the page", || {
        (browser.text("#job-state")? == "knitting").then_some(())
    });
    wait(&browser, "passes after the moved place", || {
        (pass_shown(&browser)? > target + 1).then_some(())
    });

    // Unplug the machine: a banner says so; plugged in again, the link comes back and the
    // driver asks to confirm the place before knitting on.
    mock.unplug();
    wait(&browser, "the lost-link banner", || {
        let text = browser.text("#banner-machine")?;
        (browser.shown("#banner-machine") && text.contains("lost")).then_some(())
    });
    screenshot(&browser, "link-lost", 1280, 800);
    let mock = MockProcess::plug_in(&link, 40.0, &dir.join("mock-1.log"));
    wait(&browser, "the banner gone after the replug", || {
        (!browser.shown("#banner-machine")).then_some(())
    });
    wait(&browser, "the resume confirmation", || {
        browser.shown("#btn-confirm-resume").then_some(())
    });
    let asked = pass_shown(&browser).unwrap();
    browser.click("#btn-confirm-resume");
    wait(&browser, "knitting on after the confirmation", || {
        (!browser.shown("#confirm-panel") && pass_shown(&browser)? > asked).then_some(())
    });
    assert_eq!(state_of(&get(&format!("/v1/jobs/{vest}"))), "knitting");

    // Cancel the vest with its confirmation; the machine is free again.
    browser.click("#btn-cancel");
    wait(&browser, "the cancel question", || {
        browser.shown("#confirm-yes").then_some(())
    });
    browser.click("#confirm-yes");
    wait(&browser, "the vest cancelled", || {
        (state_of(&get(&format!("/v1/jobs/{vest}"))) == "cancelled").then_some(())
    });
    wait(&browser, "the machine free on the page", || {
        browser.shown("#machine-idle").then_some(())
    });
    drop(mock);
});

knitd_test!(console_refuses_until_the_token_is_given, |dir| {
    let port = free_port();
    let token = "s3cret-console-token";
    let config = write_config(
        dir,
        port,
        &format!("token = \"{token}\""),
        "[[machine]]\nname = \"hand\"\nport = \"assist\"\n",
    );
    let mut serve = Serve::start(&config);
    let api = SocketAddr::from(([127, 0, 0, 1], port));
    // The page itself is public (it holds no data); the API is not.
    let page = http(api, "GET", "/", &[], None).unwrap();
    assert_eq!(page.status, 200);
    assert!(page
        .header("content-security-policy")
        .is_some_and(|p| p.contains("default-src 'none'")));
    assert_eq!(http(api, "GET", "/v1/jobs", &[], None).unwrap().status, 401);

    let browser = Browser::start(800, 480);
    let url = format!("http://127.0.0.1:{port}/");
    browser.goto(&url);
    wait(&browser, "the sign-in form", || {
        browser.shown("#view-login").then_some(())
    });
    assert!(!browser.shown("#view-queue"), "no queue before the token");
    browser.type_into("#token", "wrong-token");
    browser.click("#login-submit");
    wait(&browser, "the refusal", || {
        browser
            .text("#login-error")
            .filter(|t| t.contains("refused"))
            .map(drop)
    });
    assert!(browser.shown("#view-login") && !browser.shown("#view-queue"));
    browser.type_into("#token", token);
    browser.click("#login-submit");
    wait(&browser, "the queue after signing in", || {
        (browser.shown("#view-queue") && browser.shown("#queue-empty")).then_some(())
    });
    wait(&browser, "online", || {
        (browser.text("#daemon-state")? == "online").then_some(())
    });
    assert!(
        !browser.url().contains(token),
        "the token is not in the URL"
    );
    assert_eq!(
        browser.js(
            "return sessionStorage.getItem('knitd.console.token');",
            json!([])
        ),
        token,
        "the token is kept in the browser session"
    );
    // A reload keeps the session.
    browser.goto(&url);
    wait(&browser, "the queue after a reload", || {
        browser.shown("#view-queue").then_some(())
    });

    // The daemon goes away: a banner; it comes back: the page picks up by itself.
    serve.signal(Signal::SIGTERM);
    wait(&browser, "the lost-daemon banner", || {
        let text = browser.text("#banner-daemon")?;
        (browser.shown("#banner-daemon") && text.contains("lost")).then_some(())
    });
    assert_eq!(browser.text("#daemon-state").unwrap(), "offline");
    drop(serve);
    let _serve = Serve::start(&config);
    wait(&browser, "the banner gone after the restart", || {
        (!browser.shown("#banner-daemon") && browser.text("#daemon-state")? == "online")
            .then_some(())
    });

    // Signing out forgets the token.
    browser.click("#logout");
    wait(&browser, "the sign-in form again", || {
        browser.shown("#view-login").then_some(())
    });
    assert_eq!(
        browser.js(
            "return sessionStorage.getItem('knitd.console.token');",
            json!([])
        ),
        Value::Null
    );
});

/// The routes of the API's router, from its source (`.route("…", get(…))`).
fn routes_in_source() -> Vec<(String, String)> {
    let src = fs::read_to_string(crate::util::repo_root().join("src/daemon/api.rs")).unwrap();
    let mut routes = Vec::new();
    for part in src.split(".route(\"").skip(1) {
        let Some((path, rest)) = part.split_once('"') else {
            continue;
        };
        let rest = rest.trim_start_matches([',', ' ', '\n']);
        for method in ["get", "post", "put", "delete", "patch"] {
            if rest.starts_with(&format!("{method}(")) {
                routes.push((method.to_string(), path.to_string()));
            }
        }
    }
    routes.sort();
    routes
}

knitd_test!(openapi_lists_the_routes_that_exist, |dir| {
    let port = free_port();
    let config = write_config(dir, port, "", "");
    let _serve = Serve::start(&config);
    let api = SocketAddr::from(([127, 0, 0, 1], port));
    let reply = http(api, "GET", "/v1/openapi.json", &[], None).unwrap();
    assert_eq!(reply.status, 200);
    assert_eq!(reply.header("content-type"), Some("application/json"));
    let doc = reply.json();
    assert_eq!(doc["openapi"], "3.0.3");
    let mut listed: Vec<(String, String)> = doc["paths"]
        .as_object()
        .unwrap()
        .iter()
        .flat_map(|(path, ops)| {
            ops.as_object()
                .unwrap()
                .keys()
                .map(move |m| (m.clone(), path.clone()))
        })
        .collect();
    listed.sort();
    let source = routes_in_source();
    assert!(source.len() >= 10, "routes found in api.rs: {source:?}");
    assert_eq!(listed, source, "the OpenAPI file and the router disagree");

    // Every listed route answers as itself (not the router's bare 404), and docs/daemon.md
    // documents each one.
    let docs = fs::read_to_string(crate::util::repo_root().join("docs/daemon.md")).unwrap();
    for (method, path) in &listed {
        assert!(
            docs.contains(&format!("{} {path}", method.to_uppercase())),
            "docs/daemon.md does not document {method} {path}"
        );
        if path == "/v1/events" {
            continue; // an endless stream
        }
        let concrete = path.replace("{id}", "no-such-job");
        let body = (method == "post").then_some(&br#"{"machine":"m","command":"pause"}"#[..]);
        let reply = http(
            api,
            &method.to_uppercase(),
            &concrete,
            &[("Content-Type", "application/json")],
            body,
        )
        .unwrap();
        if path.contains("{id}") {
            assert_eq!(reply.status, 404, "{method} {path}");
            let error = reply.json()["error"].as_str().unwrap_or("").to_string();
            assert!(error.contains("no-such-job"), "{method} {path}: {error}");
        } else {
            assert_eq!(reply.status, 200, "{method} {path}");
        }
    }
});

knitd_test!(demo_console_keeps_the_daemon_for_the_page, |dir| {
    use std::io::BufRead;
    let mut child = crate::util::knitd()
        .args(["demo", "--console", "--dir"])
        .arg(dir)
        .stdout(Stdio::piped())
        .stderr(fs::File::create(dir.join("demo.log")).unwrap())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(600);
    let mut lines = Vec::new();
    let addr: SocketAddr = loop {
        let line = rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .unwrap_or_else(|_| panic!("no 'keeps running' line; the demo printed {lines:#?}"));
        lines.push(line.clone());
        if line.starts_with("knitd keeps running for the console at http://") {
            let url = line.split_whitespace().nth(7).unwrap_or("");
            let hostport = url.trim_start_matches("http://").trim_end_matches('/');
            break hostport.parse().unwrap();
        }
    };
    assert!(
        lines
            .iter()
            .any(|l| l.contains("console") && l.contains(&addr.to_string())),
        "the address is printed at the start too: {lines:#?}"
    );
    let page = http(addr, "GET", "/", &[], None).unwrap();
    assert_eq!(page.status, 200);
    assert!(String::from_utf8_lossy(&page.body).contains("knitd console"));
    let jobs = http(addr, "GET", "/v1/jobs", &[], None).unwrap().json();
    assert_eq!(jobs[0]["state"], "done", "{jobs}");
    let machines = http(addr, "GET", "/v1/machines", &[], None).unwrap().json();
    let names: Vec<&str> = machines
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|m| m["name"].as_str())
        .collect();
    assert_eq!(names, ["mock", "mock-slow", "hand"]);
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, Signal::SIGTERM).unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "Ctrl-C / SIGTERM stops the demo cleanly");
});

#[test]
fn readme_shows_a_console_screenshot() {
    let readme = fs::read_to_string(crate::util::repo_root().join("README.md")).unwrap();
    let picture = readme
        .split("](")
        .skip(1)
        .filter_map(|rest| rest.split(')').next())
        .find(|link| link.starts_with("docs/console") && link.ends_with(".png"))
        .expect("the README shows a console screenshot");
    let bytes = fs::read(crate::util::repo_root().join(picture)).unwrap();
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{picture} is a PNG"
    );
}
