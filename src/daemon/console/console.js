// knitd operator console: the queue and the running job, live over the control API's
// server-sent events. Plain JavaScript, no build step; served by the daemon itself.
// The API token (when the daemon asks for one) lives in sessionStorage, never in a URL.
"use strict";

(() => {
  const TOKEN_KEY = "knitd.console.token";
  const MACHINE_KEY = "knitd.console.machine";
  const VIEW_KEY = "knitd.console.view";
  /// Job states in which a job can be started on a machine (as the daemon's `can_knit`).
  const KNITTABLE = ["planned", "interrupted", "cancelled", "done"];
  const RUNNING = ["knitting", "paused"];
  /// No byte on the event stream for this long (the daemon sends a keep-alive every 15 s):
  /// the connection is dead even if the socket did not say so.
  const STREAM_SILENCE_MS = 40000;

  /// `#queue`, `#machine` or `#machine/<name>` picks the view (a kiosk panel beside a machine
  /// can bookmark its machine); the token never goes into the address.
  function fromHash() {
    const [view, machine] = decodeURIComponent(location.hash.slice(1)).split("/");
    return { view: view === "machine" || view === "queue" ? view : null, machine: machine || null };
  }
  const linked = fromHash();

  const state = {
    token: sessionStorage.getItem(TOKEN_KEY),
    /// The daemon refused us without a (right) token at least once.
    tokenNeeded: false,
    online: false,
    view: linked.view || (sessionStorage.getItem(VIEW_KEY) === "machine" ? "machine" : "queue"),
    machine: linked.machine || sessionStorage.getItem(MACHINE_KEY),
    jobs: [],
    machines: [],
    deliveries: [],
    /// jobId → sheet view (`/v1/jobs/{id}/sheet`), or a promise while loading.
    sheets: new Map(),
    /// jobId → object URL of the knitting-map picture.
    pictures: new Map(),
    backCount: 1,
    loginWaiters: [],
    streamAbort: null,
    /// Last position shown, to scroll the map only when it changes.
    shownCourse: null,
  };

  const $ = (id) => document.getElementById(id);

  /// Builds an element; strings become text nodes (never HTML: job names come from users).
  function el(tag, attrs, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === null || v === undefined || v === false) continue;
      if (k === "class") node.className = v;
      else if (k === "dataset") Object.assign(node.dataset, v);
      else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
      else node.setAttribute(k, v === true ? "" : v);
    }
    for (const c of children.flat()) {
      if (c === null || c === undefined || c === false) continue;
      node.append(c instanceof Node ? c : String(c));
    }
    return node;
  }

  // ---------------------------------------------------------------- the API

  class AuthError extends Error {}
  class ApiError extends Error {
    constructor(status, message) {
      super(message);
      this.status = status;
    }
  }

  function headers(json) {
    const h = {};
    if (state.token) h.Authorization = "Bearer " + state.token;
    if (json) h["Content-Type"] = "application/json";
    return h;
  }

  async function api(method, path, body) {
    let res;
    try {
      res = await fetch(path, {
        method,
        headers: headers(body !== undefined),
        body: body === undefined ? undefined : JSON.stringify(body),
        cache: "no-store",
      });
    } catch (e) {
      daemonLost("cannot reach knitd (" + e.message + ")");
      throw e;
    }
    if (res.status === 401) {
      tokenRefused();
      throw new AuthError("the API token was refused");
    }
    if (!res.ok) {
      let message = res.status + " " + res.statusText;
      try {
        const j = await res.json();
        message = j.error + (j.help ? " — " + j.help : "");
      } catch (_) {
        // Not JSON: keep the status line.
      }
      throw new ApiError(res.status, message);
    }
    return res;
  }

  const getJson = async (path) => (await api("GET", path)).json();

  async function refreshJobs() {
    // The newest page of jobs (the list is paginated; a shop floor keeps years of jobs).
    state.jobs = await getJson("/v1/jobs?recent=200");
  }
  async function refreshMachines() {
    state.machines = await getJson("/v1/machines");
  }
  async function refreshDeliveries() {
    state.deliveries = await getJson("/v1/deliveries");
  }
  async function refreshAll() {
    await Promise.all([refreshJobs(), refreshMachines(), refreshDeliveries()]);
    render();
  }

  // Refreshes asked for by events are gathered for a moment: a fast machine sends many.
  const pending = new Set();
  let pendingTimer = null;
  function schedule(...what) {
    what.forEach((w) => pending.add(w));
    if (pendingTimer) return;
    pendingTimer = setTimeout(async () => {
      pendingTimer = null;
      const todo = [...pending];
      pending.clear();
      try {
        await Promise.all(
          todo.map((w) =>
            w === "jobs" ? refreshJobs() : w === "machines" ? refreshMachines() : refreshDeliveries()
          )
        );
        render();
      } catch (e) {
        handleError(e);
      }
    }, 150);
  }

  // ------------------------------------------------------- live: the event stream

  async function followEvents() {
    let delay = 1000;
    for (;;) {
      if (state.tokenNeeded && !state.token) await loggedIn();
      const abort = new AbortController();
      state.streamAbort = abort;
      let silence = null;
      const watch = () => {
        clearTimeout(silence);
        silence = setTimeout(() => abort.abort(), STREAM_SILENCE_MS);
      };
      try {
        watch();
        const res = await fetch("/v1/events", {
          headers: headers(false),
          signal: abort.signal,
          cache: "no-store",
        });
        if (res.status === 401) {
          clearTimeout(silence);
          tokenRefused();
          continue;
        }
        if (!res.ok || !res.body) throw new Error("the event stream answered " + res.status);
        await refreshAll();
        daemonBack();
        delay = 1000;
        const reader = res.body.getReader();
        const decoder = new TextDecoder();
        let buffer = "";
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          watch();
          buffer += decoder.decode(value, { stream: true }).replace(/\r\n?/g, "\n");
          let end;
          while ((end = buffer.indexOf("\n\n")) >= 0) {
            const block = buffer.slice(0, end);
            buffer = buffer.slice(end + 2);
            onBlock(block);
          }
        }
        throw new Error("the event stream ended");
      } catch (e) {
        clearTimeout(silence);
        if (e instanceof AuthError) continue;
        if (state.streamAbort !== abort) continue; // signed out: a new stream starts
        daemonLost(e.name === "AbortError" ? "no answer from knitd" : e.message);
        await sleep(delay);
        delay = Math.min(delay * 2, 5000);
      }
    }
  }

  function onBlock(block) {
    let name = "message";
    const data = [];
    for (const line of block.split("\n")) {
      if (line.startsWith(":")) continue;
      if (line.startsWith("event:")) name = line.slice(6).trim();
      else if (line.startsWith("data:")) data.push(line.slice(5).replace(/^ /, ""));
    }
    if (!data.length) return;
    let event = null;
    try {
      event = JSON.parse(data.join("\n"));
    } catch (_) {
      // `lagged` carries a number; others are JSON.
    }
    if (name === "job") schedule("jobs", "machines");
    else if (name === "knit") {
      schedule("machines");
      const kind = event && event.event && event.event.event;
      if (kind !== "link") schedule("jobs");
      if (kind === "failed") notice(event.machine + ": " + event.event.message);
    } else if (name === "delivery") schedule("deliveries", "jobs");
    else if (name === "lagged") schedule("jobs", "machines", "deliveries");
  }

  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

  function daemonLost(why) {
    state.online = false;
    const b = $("banner-daemon");
    b.textContent =
      "Connection to knitd lost: " + why + ". Retrying — what you see may be out of date.";
    b.hidden = false;
    setPill($("daemon-state"), "offline", "offline");
    document.body.classList.add("stale");
  }

  function daemonBack() {
    state.online = true;
    $("banner-daemon").hidden = true;
    setPill($("daemon-state"), "online", "online");
    document.body.classList.remove("stale");
  }

  let noticeTimer = null;
  function notice(text) {
    const b = $("banner-error");
    b.textContent = text;
    b.hidden = false;
    clearTimeout(noticeTimer);
    noticeTimer = setTimeout(() => (b.hidden = true), 12000);
  }

  function handleError(e) {
    if (e instanceof AuthError) return;
    if (e instanceof ApiError) notice(e.message);
    // Network errors already raised the daemon banner.
  }

  // ------------------------------------------------------------------ sign in

  function tokenRefused() {
    const hadToken = !!state.token;
    state.tokenNeeded = true;
    state.token = null;
    sessionStorage.removeItem(TOKEN_KEY);
    $("login-error").textContent = hadToken
      ? "knitd refused the token. Sign in again."
      : "";
    showView("login");
  }

  const loggedIn = () => new Promise((resolve) => state.loginWaiters.push(resolve));

  async function submitLogin(ev) {
    ev.preventDefault();
    const input = $("token");
    const token = input.value.trim();
    if (!token) return;
    $("login-error").textContent = "";
    let res;
    try {
      res = await fetch("/v1/status", {
        headers: { Authorization: "Bearer " + token },
        cache: "no-store",
      });
    } catch (e) {
      $("login-error").textContent = "Cannot reach knitd: " + e.message;
      return;
    }
    if (res.status === 401) {
      $("login-error").textContent = "knitd refused this token.";
      input.select();
      return;
    }
    if (!res.ok) {
      $("login-error").textContent = "knitd answered " + res.status + ".";
      return;
    }
    input.value = "";
    state.token = token;
    sessionStorage.setItem(TOKEN_KEY, token);
    showView(state.view === "login" ? "queue" : state.view);
    state.loginWaiters.splice(0).forEach((resolve) => resolve());
  }

  function signOut() {
    state.token = null;
    sessionStorage.removeItem(TOKEN_KEY);
    state.tokenNeeded = true;
    if (state.streamAbort) {
      const a = state.streamAbort;
      state.streamAbort = null;
      a.abort();
    }
    state.jobs = [];
    state.machines = [];
    for (const url of state.pictures.values()) URL.revokeObjectURL(url);
    state.pictures.clear();
    state.sheets.clear();
    $("login-error").textContent = "";
    showView("login");
  }

  // ------------------------------------------------------------------ views

  function showView(view) {
    if (state.tokenNeeded && !state.token) view = "login";
    if (view !== "login") {
      state.view = view;
      sessionStorage.setItem(VIEW_KEY, view);
      const hash =
        "#" + view + (view === "machine" && state.machine ? "/" + encodeURIComponent(state.machine) : "");
      if (location.hash !== hash) history.replaceState(null, "", hash);
    }
    for (const v of ["login", "queue", "machine"]) $("view-" + v).hidden = v !== view;
    $("tab-queue").setAttribute("aria-current", view === "queue" ? "page" : "false");
    $("tab-machine").setAttribute("aria-current", view === "machine" ? "page" : "false");
    document.body.dataset.view = view;
    $("logout").hidden = !state.token;
    if (view === "login") {
      setPill($("daemon-state"), "login", "sign in");
      $("token").focus();
    } else render();
  }

  function render() {
    if (document.body.dataset.view === "login") return;
    renderBanners();
    if (state.view === "queue") {
      $("machine-picker").hidden = true;
      renderQueue();
    } else renderMachine();
    const busy = state.machines.filter((m) => m.job).length;
    $("tab-machine").dataset.busy = busy ? "yes" : "no";
  }

  function renderBanners() {
    const lost = state.machines.filter((m) => m.job && m.lost);
    const b = $("banner-machine");
    if (lost.length) {
      b.textContent = lost
        .map(
          (m) =>
            "Link to machine " +
            m.name +
            " lost — " +
            m.lost.replace(/[.;]?\s*reconnecting\.?$/, "") +
            ". knitd is reconnecting; the job goes on at the saved course once you confirm."
        )
        .join(" ");
      b.hidden = false;
    } else b.hidden = true;
  }

  function setPill(node, value, text) {
    node.dataset.state = value;
    node.textContent = text;
  }

  // ------------------------------------------------------------------ queue

  function time(iso) {
    if (!iso) return null;
    const d = new Date(iso);
    if (isNaN(d)) return iso;
    const sameDay = d.toDateString() === new Date().toDateString();
    return sameDay ? d.toLocaleTimeString() : d.toLocaleString();
  }

  function seconds(s) {
    if (s < 1) return s.toFixed(2) + " s";
    if (s < 90) return s.toFixed(1) + " s";
    const m = Math.floor(s / 60);
    if (m < 90) return m + " min " + Math.round(s - m * 60) + " s";
    return Math.floor(m / 60) + " h " + (m % 60) + " min";
  }

  function span(fromIso, toIso) {
    const a = Date.parse(fromIso);
    const b = Date.parse(toIso);
    return isNaN(a) || isNaN(b) ? null : seconds(Math.max(0, (b - a) / 1000));
  }

  function machineOf(job) {
    return state.machines.find((m) => m.job === job.id) || null;
  }

  function totalPasses(job) {
    const sheet = state.sheets.get(job.id);
    return sheet && !(sheet instanceof Promise) ? sheet.passes.length : null;
  }

  function progressOf(job) {
    if (job.stage) {
      const total = job.stage_total;
      return el(
        "div",
        { class: "progress" },
        el("span", { class: "stage" }, job.stage),
        total > 0
          ? [
              el("progress", { max: total, value: Math.min(job.stage_done, total) }),
              el("span", { class: "muted" }, job.stage_done + " / " + total),
            ]
          : null
      );
    }
    const m = machineOf(job);
    if (m && m.position) {
      const total = totalPasses(job);
      return el(
        "div",
        { class: "progress" },
        el("span", { class: "stage" }, "on " + m.name),
        total ? el("progress", { max: total, value: Math.min(m.position.pass, total) }) : null,
        el(
          "span",
          { class: "muted" },
          "pass " + m.position.pass + (total ? " / " + total : "") + courseText(m.position.course)
        )
      );
    }
    if (job.cursor_pass !== null && job.cursor_pass !== undefined) {
      return el(
        "div",
        { class: "progress muted" },
        "last pass knitted: " + job.cursor_pass + courseText(job.cursor_course)
      );
    }
    return null;
  }

  const courseText = (c) => (c === null || c === undefined ? "" : " (course " + c + ")");

  function datOf(job) {
    const mine = state.deliveries.filter((d) => d.job_id === job.id);
    if (mine.length) {
      return mine.map((d) =>
        d.delivered
          ? el(
              "div",
              { class: "dat ok", dataset: { dat: "delivered" } },
              "DAT " + d.file_name + " on the share since " + time(d.delivered_at)
            )
          : el(
              "div",
              { class: "dat waiting", dataset: { dat: "waiting" } },
              "DAT " +
                d.file_name +
                " waiting in the spool (" +
                d.attempts +
                (d.attempts === 1 ? " attempt" : " attempts") +
                (d.last_error ? "; last error: " + d.last_error : "") +
                (d.next_attempt_ms ? "; next try " + time(new Date(d.next_attempt_ms).toISOString()) : "") +
                ")"
            )
      );
    }
    if (job.dat) {
      return el(
        "div",
        { class: "dat", dataset: { dat: "local" } },
        "DAT in the plan folder: " + job.dat + " (no share delivery)"
      );
    }
    return null;
  }

  /// Runs `action` on the job as it is now (a button may outlive the data it was drawn from).
  function withJob(id, action) {
    const job = state.jobs.find((j) => j.id === id);
    if (job) action(job);
  }

  function freeMachines() {
    return state.machines.filter((m) => !m.job);
  }

  function actionsOf(job) {
    const acts = [];
    const m = machineOf(job);
    if (m) {
      acts.push(
        el(
          "button",
          { type: "button", class: "big primary", onclick: () => openMachine(m.name) },
          "Open " + m.name
        )
      );
    } else if (job.state === "interrupted" && job.machine) {
      acts.push(
        el(
          "button",
          {
            type: "button",
            class: "big primary",
            dataset: { action: "resume" },
            onclick: () => withJob(job.id, resumeInterrupted),
          },
          "Resume…"
        ),
        el(
          "button",
          { type: "button", class: "big danger", onclick: () => withJob(job.id, cancelJob) },
          "Cancel…"
        )
      );
    } else if (KNITTABLE.includes(job.state)) {
      const free = freeMachines();
      if (free.length) {
        const select = el(
          "select",
          { class: "machine-select", "aria-label": "machine for " + job.name },
          free.map((f) =>
            el("option", { value: f.name }, f.name + (f.assist ? " (by hand)" : ""))
          )
        );
        const preferred = free.find((f) => f.name === state.machine);
        if (preferred) select.value = preferred.name;
        acts.push(
          select,
          el(
            "button",
            {
              type: "button",
              class: "big primary",
              dataset: { action: "knit" },
              onclick: () => withJob(job.id, (j) => startKnitting(j, select.value)),
            },
            job.state === "planned" ? "Knit" : "Knit again"
          )
        );
      } else if (state.machines.length) {
        acts.push(el("span", { class: "muted" }, "every machine is busy"));
      }
      if (job.state === "planned") {
        acts.push(
          el(
            "button",
            { type: "button", class: "big quiet", onclick: () => withJob(job.id, cancelJob) },
            "Cancel…"
          )
        );
      }
    }
    return acts.length ? el("div", { class: "actions" }, acts) : null;
  }

  function renderQueue() {
    const list = $("jobs");
    const jobs = [...state.jobs].reverse(); // newest first
    $("queue-empty").hidden = jobs.length > 0;
    const counts = {};
    jobs.forEach((j) => (counts[j.state] = (counts[j.state] || 0) + 1));
    $("queue-summary").textContent = Object.entries(counts)
      .map(([s, n]) => n + " " + s)
      .join(" · ");
    const cards = jobs.map((job) => {
      const times = [
        "created " + time(job.created_at),
        job.planned_at
          ? "planned " + time(job.planned_at) + " (" + span(job.created_at, job.planned_at) + ")"
          : null,
        job.finished_at ? "finished " + time(job.finished_at) : null,
      ].filter(Boolean);
      return el(
        "li",
        { class: "job state-" + job.state, dataset: { job: job.id, state: job.state } },
        el(
          "div",
          { class: "job-head" },
          el("span", { class: "badge", dataset: { state: job.state } }, job.state),
          el("span", { class: "job-name" }, job.name),
          el("span", { class: "job-id muted" }, job.id)
        ),
        slot(progressOf(job)),
        el("div", { class: "times muted" }, times.join(" · ")),
        job.stages.length
          ? el(
              "div",
              { class: "stages muted" },
              job.stages.map((s) => s.stage + " " + seconds(s.seconds)).join(" · ")
            )
          : slot(null),
        job.error
          ? el(
              "div",
              { class: "job-error" },
              el("strong", {}, job.state === "failed" ? "Failed: " : "Stopped: "),
              job.error,
              job.error_help ? el("div", { class: "help" }, "How to fix it: " + job.error_help) : null
            )
          : slot(null),
        job.failed_dir
          ? el("div", { class: "failed-dir" }, "The design was moved to the failed folder: " + job.failed_dir)
          : slot(null),
        slot(datOf(job)),
        slot(actionsOf(job))
      );
    });
    patchList(list, cards, (card) => card.dataset.job);
  }

  /// An empty, hidden stand-in for a part a card does not have now, so that every card has
  /// the same parts in the same places (see `patch`).
  function slot(node) {
    if (Array.isArray(node)) return el("div", {}, node);
    return node || el("div", { hidden: true });
  }

  /// Makes `node` look like `fresh`, replacing only the children that differ: a refresh must
  /// not swap a button (or a machine choice) from under the operator's finger.
  function patch(node, fresh) {
    for (const { name, value } of fresh.attributes) {
      if (node.getAttribute(name) !== value) node.setAttribute(name, value);
    }
    for (const { name } of [...node.attributes]) {
      if (!fresh.hasAttribute(name)) node.removeAttribute(name);
    }
    const olds = [...node.children];
    const news = [...fresh.children];
    if (olds.length !== news.length || node.children.length !== node.childNodes.length) {
      node.replaceChildren(...fresh.childNodes);
      return;
    }
    olds.forEach((old, i) => {
      if (old.outerHTML !== news[i].outerHTML) old.replaceWith(news[i]);
    });
  }

  /// Updates `list` to hold `items` (in order), keeping the nodes of items it already shows.
  function patchList(list, items, keyOf) {
    const existing = new Map([...list.children].map((c) => [keyOf(c), c]));
    const keep = new Set();
    items.forEach((fresh, i) => {
      const key = keyOf(fresh);
      keep.add(key);
      let node = existing.get(key);
      if (node) patch(node, fresh);
      else node = fresh;
      if (list.children[i] !== node) list.insertBefore(node, list.children[i] || null);
    });
    for (const [key, node] of existing) if (!keep.has(key)) node.remove();
  }

  // ------------------------------------------------------------------ machine

  function openMachine(name) {
    state.machine = name;
    sessionStorage.setItem(MACHINE_KEY, name);
    showView("machine");
  }

  function currentMachine() {
    const ms = state.machines;
    return (
      ms.find((m) => m.name === state.machine) || ms.find((m) => m.job) || ms[0] || null
    );
  }

  function loadSheet(jobId) {
    if (state.sheets.has(jobId)) return;
    const loading = getJson("/v1/jobs/" + encodeURIComponent(jobId) + "/sheet")
      .then((sheet) => {
        state.sheets.set(jobId, sheet);
        render();
      })
      .catch((e) => {
        state.sheets.delete(jobId);
        handleError(e);
      });
    state.sheets.set(jobId, loading);
    api("GET", "/v1/jobs/" + encodeURIComponent(jobId) + "/map.png")
      .then((res) => res.blob())
      .then((blob) => {
        state.pictures.set(jobId, URL.createObjectURL(blob));
        render();
      })
      .catch(() => state.pictures.set(jobId, null));
  }

  /// The sheet entry whose course the map shows for pass `pass`: the pass itself, or (cast-on,
  /// carriage move, bind-off) the nearest course pass after it, else before it.
  function courseNear(passes, pass) {
    for (let i = pass; i < passes.length; i++) if (passes[i].course !== null) return passes[i].course;
    for (let i = Math.min(pass, passes.length) - 1; i >= 0; i--)
      if (passes[i].course !== null) return passes[i].course;
    return null;
  }

  /// Short words for the link states (the pill shows more room-hungry ones in full).
  const LINK_WORDS = {
    disconnected: "offline",
    connecting: "connecting",
    waiting_for_carriage: "move carriage",
    knitting: "knitting",
    paused: "paused",
    waiting_for_operator: "waiting for you",
  };

  function renderPicker() {
    const picker = $("machine-picker");
    picker.hidden = state.view !== "machine" || state.machines.length < 2;
    const cur = currentMachine();
    const fresh = el(
      "div",
      { id: "machine-picker", class: "machine-picker", role: "tablist", "aria-label": "Machines", hidden: picker.hidden },
      state.machines.map((m) =>
        el(
          "button",
          {
            type: "button",
            role: "tab",
            class: "machine-tab",
            "aria-selected": cur && m.name === cur.name ? "true" : "false",
            dataset: { machine: m.name },
            onclick: () => openMachine(m.name),
          },
          m.name,
          el(
            "span",
            { class: "dot", dataset: { state: m.job ? m.link : "free" } },
            m.job ? LINK_WORDS[m.link] || m.link : "free"
          )
        )
      )
    );
    patch(picker, fresh);
  }

  function renderMachine() {
    renderPicker();
    const m = currentMachine();
    const idle = $("machine-idle");
    const running = $("running");
    if (!m || !m.job) {
      running.hidden = true;
      idle.hidden = false;
      idle.textContent = !m
        ? "No machines are configured ([[machine]] in knitd.toml)."
        : "Machine " +
          m.name +
          " is free. Start a planned job from the Queue." +
          (m.detail ? " Last: " + m.detail : "");
      state.shownCourse = null;
      return;
    }
    idle.hidden = true;
    running.hidden = false;
    const job = state.jobs.find((j) => j.id === m.job);
    loadSheet(m.job);
    const sheet = state.sheets.get(m.job);
    const ready = sheet && !(sheet instanceof Promise) ? sheet : null;
    const pos = m.position ? m.position.pass : 0;
    const passes = ready ? ready.passes : [];
    const entry = passes[pos] || null;
    const next = passes[pos + 1] || null;

    running.dataset.job = m.job;
    running.dataset.machine = m.name;
    running.dataset.assist = m.assist ? "yes" : "no";
    $("pass-number").textContent = String(pos);
    $("pass-total").textContent = ready ? String(passes.length) : "…";
    const course = entry ? entry.course : m.position ? m.position.course : null;
    const numberNode = $("course-number");
    if (course !== null && course !== undefined) {
      numberNode.textContent = String(course);
      numberNode.classList.remove("word");
    } else {
      numberNode.textContent = entry ? entry.what : ready && pos >= passes.length ? "end" : "–";
      numberNode.classList.add("word");
    }
    numberNode.dataset.pass = String(pos);
    const dir = entry ? entry.direction : "";
    $("direction").textContent = dir.startsWith("→") ? "→" : dir.startsWith("←") ? "←" : "·";
    $("direction").title = dir;
    $("direction").dataset.direction = dir.startsWith("→") ? "right" : dir.startsWith("←") ? "left" : "";
    $("row-counter").textContent = entry ? entry.row_counter + " · " + dir.slice(2) : "";

    const jobState = job ? job.state : "knitting";
    setPill($("job-state"), jobState, jobState);
    $("job-state").className = "badge";
    setPill($("link-state"), m.link, LINK_WORDS[m.link] || m.link);
    $("link-detail").textContent = m.detail;

    const panel = $("confirm-panel");
    if (m.confirmation) {
      panel.hidden = false;
      $("confirm-text").textContent =
        "The machine waits for you: resume at " +
        (m.confirmation.course !== null ? "course " + m.confirmation.course + ", " : "") +
        "pass " +
        m.confirmation.pass +
        "? Rip the fabric back to this course and clear the carriage first.";
    } else panel.hidden = true;

    $("now-title").textContent = entry
      ? "Now: pass " + entry.pass + " · " + entry.what
      : ready
      ? "All passes knitted"
      : "Loading the operator sheet…";
    $("now-entry").replaceChildren(...(entry ? entryNodes(entry, ready) : []));
    $("then-title").hidden = !next;
    $("then-title").textContent = next ? "Then: pass " + next.pass + " · " + next.what : "";
    $("then-entry").replaceChildren(...(next ? entryNodes(next, ready) : []));

    renderMap(m.job, ready, ready ? courseNear(passes, pos) : course);
    renderControls(m, jobState);
  }

  function entryNodes(entry, sheet) {
    const nodes = [];
    if (entry.notes.length) {
      nodes.push(el("ul", { class: "notes" }, entry.notes.map((n) => el("li", {}, n))));
    }
    nodes.push(
      el(
        "div",
        { class: "needles" },
        el("span", {}, el("b", {}, "work "), entry.work),
        el("span", {}, el("b", {}, "hold "), entry.hold)
      )
    );
    if (entry.row) {
      nodes.push(
        el(
          "div",
          { class: "row-legend muted" },
          "Fair Isle: A = feeder A (" + sheet.feeder_a + "), B = selected, feeder B (" +
            sheet.feeder_b + "), h = hold"
        ),
        rowPicture(entry.row)
      );
    }
    return nodes;
  }

  /// The row picture as runs of coloured letters (same letters as instructions.txt).
  function rowPicture(row) {
    const runs = [];
    let start = 0;
    for (let i = 1; i <= row.length; i++) {
      if (i === row.length || row[i] !== row[start]) {
        const ch = row[start];
        const cls = ch === "B" ? "b" : ch === "A" ? "a" : ch === "h" ? "h" : "o";
        runs.push(el("span", { class: cls }, row.slice(start, i)));
        start = i;
      }
    }
    return el("div", { class: "row-picture", "aria-label": "row pattern " + row }, runs);
  }

  function renderMap(jobId, sheet, course) {
    const img = $("map-img");
    const url = state.pictures.get(jobId);
    $("map-missing").hidden = url !== null;
    if (url && img.getAttribute("src") !== url) img.src = url;
    const hl = $("map-hl");
    const layout = sheet && sheet.map;
    if (!url || !layout || course === null || course === undefined || course >= layout.courses) {
      hl.hidden = true;
      delete hl.dataset.course;
      return;
    }
    const row = layout.rows[course];
    const [a, b] = layout.wale_span[course];
    hl.style.top = (row / layout.courses) * 100 + "%";
    hl.style.height = "max(6px, " + 100 / layout.courses + "%)";
    hl.style.left = (a / layout.wales) * 100 + "%";
    hl.style.width = ((b - a + 1) / layout.wales) * 100 + "%";
    hl.dataset.course = String(course);
    hl.hidden = false;
    if (state.shownCourse !== jobId + ":" + course) {
      state.shownCourse = jobId + ":" + course;
      scrollToHighlight();
    }
  }

  function scrollToHighlight() {
    const box = $("map-scroll");
    const hl = $("map-hl");
    if (hl.hidden || !$("map-img").complete) return;
    box.scrollTop = hl.offsetTop + hl.offsetHeight / 2 - box.clientHeight / 2;
  }

  function renderControls(m, jobState) {
    const running = RUNNING.includes(jobState);
    const paused = jobState === "paused" || m.link === "paused";
    // One of the two at a time, in the same place: what can be done now.
    $("btn-pause").hidden = paused;
    $("btn-resume").hidden = !paused;
    $("btn-pause").disabled = !running || paused;
    $("btn-resume").disabled = !running || !paused;
    $("btn-step").hidden = !m.assist;
    $("btn-step").disabled = !running || paused || !!m.confirmation;
    $("btn-back").disabled = !running;
    $("btn-jump").disabled = !running;
    $("btn-cancel").disabled = !running;
    $("back-count").textContent = String(state.backCount);
    $("btn-back").textContent = "";
    $("btn-back").append("Back " + state.backCount, el("kbd", {}, "B"));
    $("btn-back").setAttribute(
      "aria-label",
      "back " + state.backCount + (state.backCount === 1 ? " course" : " courses")
    );
  }

  // ------------------------------------------------------------------ actions

  const confirmDialog = $("confirm");
  let confirmResolve = null;

  /// Asks before an action that cannot be undone; resolves to true for yes.
  function ask(title, body, yes) {
    $("confirm-title").textContent = title;
    $("confirm-body").textContent = body;
    $("confirm-yes").textContent = yes;
    if (confirmDialog.open) confirmDialog.close();
    confirmDialog.showModal();
    $("confirm-no").focus();
    return new Promise((resolve) => (confirmResolve = resolve));
  }

  function answer(value) {
    if (confirmResolve) {
      const r = confirmResolve;
      confirmResolve = null;
      r(value);
    }
    if (confirmDialog.open) confirmDialog.close();
  }

  async function send(jobId, command, what) {
    try {
      await api("POST", "/v1/jobs/" + encodeURIComponent(jobId) + "/command", command);
      schedule("jobs", "machines");
    } catch (e) {
      handleError(e);
      if (e instanceof ApiError) notice(what + " failed: " + e.message);
    }
  }

  function running() {
    const m = currentMachine();
    return m && m.job ? m : null;
  }

  async function startKnitting(job, machine) {
    try {
      await api("POST", "/v1/jobs/" + encodeURIComponent(job.id) + "/knit", {
        machine,
        auto_confirm: false,
      });
      state.sheets.delete(job.id); // a re-planned job may have a new sheet
      openMachine(machine);
      schedule("jobs", "machines");
    } catch (e) {
      handleError(e);
    }
  }

  async function resumeInterrupted(job) {
    const at =
      job.cursor_pass !== null && job.cursor_pass !== undefined
        ? " after pass " + job.cursor_pass + courseText(job.cursor_course)
        : " at its saved course";
    const ok = await ask(
      "Resume " + job.name + "?",
      "knitd restarts the job on " +
        job.machine +
        at +
        ". Check that the fabric is ripped back to that place and the carriage is clear" +
        (job.error ? " (it stopped: " + job.error + ")" : "") +
        ".",
      "Yes, resume"
    );
    if (!ok) return;
    await send(job.id, { command: "resume" }, "Resume");
    openMachine(job.machine);
  }

  async function cancelJob(job) {
    const ok = await ask(
      "Cancel " + job.name + "?",
      "The machine stops selecting needles and the job ends as cancelled. It can be knitted " +
        "again later; it then asks where to resume.",
      "Yes, cancel the job"
    );
    if (ok) await send(job.id, { command: "cancel" }, "Cancel");
  }

  const actions = {
    pause() {
      const m = running();
      if (m && !$("btn-pause").disabled) send(m.job, { command: "pause" }, "Pause");
    },
    resume() {
      const m = running();
      if (m && !$("btn-resume").disabled) send(m.job, { command: "resume" }, "Resume");
    },
    step() {
      const m = running();
      if (m && m.assist && !$("btn-step").disabled) send(m.job, { command: "step" }, "Step");
    },
    confirmResume() {
      const m = running();
      if (m && m.confirmation) send(m.job, { command: "confirm_resume" }, "Confirm");
    },
    async back() {
      const m = running();
      if (!m || $("btn-back").disabled) return;
      const n = state.backCount;
      const ok = await ask(
        "Go back " + n + (n === 1 ? " course?" : " courses?"),
        "Rip back " +
          n +
          (n === 1 ? " course" : " courses") +
          " on the machine first: knitd knits " +
          (n === 1 ? "it" : "them") +
          " again from there (a line the machine already has is knitted first).",
        "Yes, go back " + n
      );
      if (ok) {
        await send(m.job, { command: "back", courses: n }, "Back");
        setBack(1);
      }
    },
    async jump() {
      const m = running();
      if (!m || $("btn-jump").disabled) return;
      const input = $("jump-course");
      const course = Number.parseInt(input.value, 10);
      if (!Number.isInteger(course) || course < 0) {
        input.focus();
        notice("Type the course to jump to first.");
        return;
      }
      const ok = await ask(
        "Jump to course " + course + "?",
        "knitd continues at course " +
          course +
          ": the courses in between are skipped or knitted again. Set the fabric and the " +
          "needles for that course first.",
        "Yes, jump to " + course
      );
      if (ok) {
        await send(m.job, { command: "jump", course }, "Jump");
        input.value = "";
      }
    },
    async cancel() {
      const m = running();
      if (!m || $("btn-cancel").disabled) return;
      const job = state.jobs.find((j) => j.id === m.job) || { id: m.job, name: m.job };
      await cancelJob(job);
    },
  };

  function setBack(n) {
    state.backCount = Math.max(1, Math.min(99, n));
    render();
  }

  // ------------------------------------------------------------------ wiring

  function wire() {
    $("login-form").addEventListener("submit", submitLogin);
    $("logout").addEventListener("click", signOut);
    $("tab-queue").addEventListener("click", () => showView("queue"));
    $("tab-machine").addEventListener("click", () => showView("machine"));
    $("btn-pause").addEventListener("click", actions.pause);
    $("btn-resume").addEventListener("click", actions.resume);
    $("btn-step").addEventListener("click", actions.step);
    $("btn-back").addEventListener("click", actions.back);
    $("btn-jump").addEventListener("click", actions.jump);
    $("btn-cancel").addEventListener("click", actions.cancel);
    $("btn-confirm-resume").addEventListener("click", actions.confirmResume);
    $("back-less").addEventListener("click", () => setBack(state.backCount - 1));
    $("back-more").addEventListener("click", () => setBack(state.backCount + 1));
    $("confirm-yes").addEventListener("click", () => answer(true));
    $("confirm-no").addEventListener("click", () => answer(false));
    confirmDialog.addEventListener("cancel", () => answer(false));
    confirmDialog.addEventListener("close", () => answer(false));
    $("map-img").addEventListener("load", scrollToHighlight);
    $("jump-course").addEventListener("keydown", (e) => {
      if (e.key === "Enter") {
        e.preventDefault();
        actions.jump();
      }
    });
    document.addEventListener("keydown", onKey);
    window.addEventListener("hashchange", () => {
      const want = fromHash();
      if (want.machine) state.machine = want.machine;
      if (want.view) showView(want.view);
    });
    // Planning progress is not pushed as events: look while something plans, and now and
    // then in any case (a missed event costs at most this long).
    setInterval(() => {
      if (!state.online) return;
      if (state.jobs.some((j) => j.state === "queued" || j.state === "planning")) schedule("jobs");
    }, 1000);
    setInterval(() => {
      if (state.online) schedule("jobs", "machines", "deliveries");
    }, 10000);
  }

  /// Desktop shortcuts (shown on the buttons); never while typing or while a dialog is open.
  function onKey(e) {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    if (confirmDialog.open || document.body.dataset.view === "login") return;
    const tag = e.target && e.target.tagName;
    if (tag === "INPUT" || tag === "SELECT" || tag === "TEXTAREA") return;
    const key = e.key.toLowerCase();
    const machineView = state.view === "machine";
    const map = {
      q: () => showView("queue"),
      m: () => showView("machine"),
      p: machineView && actions.pause,
      r: machineView && actions.resume,
      s: machineView && actions.step,
      y: machineView && actions.confirmResume,
      b: machineView && actions.back,
      j: machineView && (() => ($("jump-course").value ? actions.jump() : $("jump-course").focus())),
      c: machineView && actions.cancel,
      "+": machineView && (() => setBack(state.backCount + 1)),
      "-": machineView && (() => setBack(state.backCount - 1)),
    };
    const act = map[key];
    if (act) {
      e.preventDefault();
      act();
    }
  }

  wire();
  showView(state.view);
  followEvents();
})();
