// The mluas dashboard: the chain drawn live from the public event stream (`GET /api/v1/events`,
// `state` at 25 Hz, interpolated to the browser's frame rate), live plots (uPlot), the simulation's
// controls and the mission form (the public HTTP API, the bearer token on mutations when given),
// and the event log. No other interface: it is a living example of the API. Served by `replay`,
// the same page shows a recording from its playhead (the history says `replay`), with a seek bar.
"use strict";
(() => {
  const RATE_HZ = 25;           // state events per second asked for
  const WINDOW_S = 30;          // seconds of history in the plots
  const TRAIL = 150;            // points of the centre's trail
  const $ = (id) => document.getElementById(id);
  const canvas = $("chain");
  const ctx = canvas.getContext("2d");

  // What the page knows: the last two states (for interpolation), the history, the run.
  const live = { prev: null, last: null, lastAt: 0, run: null, trail: [], history: [], phases: {}, intercepts: [], path: [] };
  // What was drawn last, in canvas pixels, for the tests (and anyone curious).
  const drawn = { mavs: [], payloads: [], objects: [], intercepts: [], path: [], frame: 0, scale: 0 };
  window.mluasDashboard = { drawn, live };

  // ---- the stream -------------------------------------------------------------------------
  let source = null;
  function setLink(up, text) {
    const el = $("link");
    el.textContent = text;
    el.className = "link " + (up ? "up" : "down");
  }
  function connect() {
    source = new EventSource(`/api/v1/events?rate=${RATE_HZ}`);
    source.onopen = () => setLink(true, replay.on ? "replay" : "live");
    source.onerror = () => {
      setLink(false, "reconnecting…");
      if (source.readyState === EventSource.CLOSED) {
        setTimeout(connect, 1000); // the browser gave up (an HTTP error): try again ourselves
      }
    };
    source.addEventListener("state", (e) => onState(JSON.parse(e.data)));
    for (const name of EVENTS) source.addEventListener(name, (e) => onEvent(name, JSON.parse(e.data)));
    // A replay's playhead jumped (a seek here or in Foxglove): the page starts again from there.
    source.addEventListener("seek", () => recall(true));
  }
  const EVENTS = ["phase_change", "pick", "miss", "set_down", "fault_injected", "fault_cleared", "wind_changed",
    "intercept_replanned", "intercept_aborted", "exit", "mission", "failsafe", "lagged"];

  // What happened before the page opened: the run's last 30 s of states and its events so far
  // (`GET /api/v1/history`), drawn and logged as if they had been streamed.
  // `fresh`: forget what the page shows first, keeping only the states streamed since the answer.
  async function recall(fresh = false) {
    try {
      const past = await call("GET", "/api/v1/history");
      if (past.replay && !replay.on) enterReplay(past.replay);
      if (fresh) {
        const last = past.states.length ? past.states.at(-1).sim_time : Infinity;
        const newer = live.history.filter((s) => s.run === past.run && s.sim_time > last);
        forget();
        $("log").replaceChildren();
        past.states.push(...newer);
      }
      for (const s of past.states) onState(s);
      if (past.events_dropped) log(`(${past.events_dropped} earlier events not kept)`);
      for (const e of past.events) if (EVENTS.includes(e.event)) onEvent(e.event, e.data);
    } catch { /* not up yet: the stream fills the page */ }
  }

  // A new run, or a replay's jump: the plots, trail and summary start again.
  function forget() {
    live.trail = [];
    live.history = [];
    live.prev = null;
    live.phases = {};
    $("summary").textContent = "";
  }
  function onState(s) {
    if (s.run !== live.run) {
      if (live.run !== null) log(`run ${s.run} started`);
      live.run = s.run;
      forget();
    }
    live.prev = live.last && live.last.run === s.run ? live.last : null;
    live.last = s;
    live.lastAt = performance.now();
    live.history.push(s);
    while (live.history.length && s.sim_time - live.history[0].sim_time > WINDOW_S) live.history.shift();
    accumulate(s);
    const mode = s.exit_status ? `ended: ${s.exit_status.status}` : s.mode;
    $("clock").textContent = `run ${s.run} · ${s.phase} · t = ${s.sim_time.toFixed(2)} s · ${mode} · ×${s.clock.time_scale}`;
    $("pause").disabled = s.mode !== "running" && s.mode !== "failsafe";
    // A replay that has ended plays again from the start.
    $("resume").disabled = replay.on ? s.mode === "running" : s.mode !== "paused";
    plots.update();
  }

  // ---- the event log and the run's summary --------------------------------------------------
  // Newest first.
  function log(text) {
    const li = document.createElement("li");
    li.textContent = text;
    $("log").prepend(li);
    while ($("log").children.length > 200) $("log").lastChild.remove();
  }
  function onEvent(name, d) {
    switch (name) {
      case "phase_change": log(`t=${d.t.toFixed(2)} s phase ${d.from} → ${d.to}`); break;
      case "pick": log(`t=${d.t.toFixed(2)} s pick hook ${d.hook} (miss ${(d.miss_distance * 100).toFixed(1)} cm)`); break;
      case "set_down": log(`t=${d.t.toFixed(2)} s set down hook ${d.hook} at x=${d.at[0].toFixed(2)} m`); break;
      case "miss": log(`t=${d.t.toFixed(2)} s miss hook ${d.hook} (closest ${d.closest_distance.toFixed(3)} m, ${d.reason.replace("_", " ")})`); break;
      case "exit": log(`exit: ${d.status.status}${d.status.reason ? " (" + d.status.reason + ")" : ""}`); summarize(); break;
      case "mission":
        live.intercepts = d.objects;
        live.path = d.swoop_path;
        log(`mission: object x=${d.mission.object.x} z=${d.mission.object.z}, swoop ${d.swoop_start.toFixed(1)}–${d.swoop_end.toFixed(1)} s`);
        break;
      case "intercept_replanned": log(`t=${d.t.toFixed(2)} s intercept re-planned: x=${d.intercept[0].toFixed(2)} m at ${d.grasp_time.toFixed(1)} s`); break;
      case "intercept_aborted": log(`t=${d.t.toFixed(2)} s intercept aborted: ${d.reason}`); break;
      case "fault_injected": log(`t=${d.t.toFixed(2)} s fault ${d.id}: ${d.fault.kind} ${describe(d.fault)}`); break;
      case "fault_cleared": log(`t=${d.t.toFixed(2)} s fault ${d.id} cleared (${d.fault.kind})`); break;
      case "wind_changed": log(`t=${d.t.toFixed(2)} s wind ${d.wind.mean_speed} m/s towards ${d.wind.direction}°, turbulence ${d.wind.turbulence}`); break;
      case "failsafe": log(`failsafe: ${JSON.stringify(d)}`); break;
      case "lagged": log(`missed ${d} notices`); break;
    }
  }
  // A fault's own fields, as `name=value` (its kind, at and until said elsewhere).
  function describe(fault) {
    return Object.entries(fault).filter(([k]) => !["kind", "at", "until"].includes(k))
      .map(([k, v]) => `${k}=${v}`).join(" ");
  }
  // Per-phase RMS and max of the tracking errors, over the samples streamed (25 Hz).
  function accumulate(s) {
    const p = (live.phases[s.phase] ??= { n: 0, sq: [0, 0, 0, 0, 0], max: [0, 0, 0, 0, 0] });
    const e = errors(s);
    p.n += 1;
    e.forEach((v, k) => { p.sq[k] += v * v; p.max[k] = Math.max(p.max[k], Math.abs(v)); });
  }
  function errors(s) {
    const e = s.tracking_error;
    return [e.x, e.z, e.theta[0], e.theta[1], e.theta[2]];
  }
  function summarize() {
    const s = live.last;
    const picks = s ? s.payloads.filter((p) => p.attached).length : 0;
    const rows = Object.entries(live.phases).map(([phase, p]) =>
      `${phase}: RMS e_x ${Math.sqrt(p.sq[0] / p.n).toFixed(4)} m, e_z ${Math.sqrt(p.sq[1] / p.n).toFixed(4)} m; ` +
      `max |e_x| ${p.max[0].toFixed(4)} m, |e_z| ${p.max[1].toFixed(4)} m`);
    $("summary").textContent = `picks: ${picks} of 3. ${rows.join(" · ")}`;
  }

  // ---- drawing ------------------------------------------------------------------------------
  const lerp = (a, b, f) => a + (b - a) * f;
  // The state at the browser's frame: between the last two samples, by how far the next is due.
  function interpolated() {
    const { prev, last, lastAt } = live;
    if (!last) return null;
    if (!prev || last.mode !== "running") return last;
    const f = Math.min(1, (performance.now() - lastAt) / (1000 / RATE_HZ));
    const p = (a, b) => ({ x: lerp(a.x, b.x, f), z: lerp(a.z, b.z, f) });
    return {
      ...last,
      mavs: last.mavs.map((m, i) => ({ ...m, position: p(prev.mavs[i].position, m.position), attitude: lerp(prev.mavs[i].attitude, m.attitude, f) })),
      payloads: last.payloads.map((q, j) => ({ ...q, position: p(prev.payloads[j].position, q.position) })),
      chain: { ...last.chain, position: { ...last.chain.position, ...p(prev.chain.position, last.chain.position) } },
    };
  }
  // Side view, x to the right and z up, metres, aspect ratio 1, fitted to the chain and its objects.
  function frame(s) {
    const xs = [0, s.mission.object.x + 2, ...s.mavs.map((m) => m.position.x)];
    const zs = [0, s.mission.altitude + 1.5, ...s.mavs.map((m) => m.position.z)];
    const [x0, x1] = [Math.min(...xs) - 1.5, Math.max(...xs) + 1.5];
    const [z0, z1] = [Math.min(...zs) - 0.5, Math.max(...zs) + 0.5];
    const scale = Math.min(canvas.width / (x1 - x0), canvas.height / (z1 - z0));
    const ox = (canvas.width - scale * (x1 - x0)) / 2, oz = (canvas.height - scale * (z1 - z0)) / 2;
    return { scale, px: (x) => ox + (x - x0) * scale, pz: (z) => canvas.height - oz - (z - z0) * scale };
  }
  // The reference chain q^d = [x, z, Θ1..3] (centre of link 2; link j along L_j [cos Θ_j, −sin Θ_j]).
  function referenceMavs(s) {
    const m = s.mavs.map((v) => v.position);
    const len = [0, 1, 2].map((j) => Math.hypot(m[j + 1].x - m[j].x, m[j + 1].z - m[j].z));
    const q = s.reference.position;
    const d = (j) => ({ x: len[j] * Math.cos(q.theta[j]), z: -len[j] * Math.sin(q.theta[j]) });
    const m2 = { x: q.x - d(1).x / 2, z: q.z - d(1).z / 2 }, m3 = { x: q.x + d(1).x / 2, z: q.z + d(1).z / 2 };
    return [{ x: m2.x - d(0).x, z: m2.z - d(0).z }, m2, m3, { x: m3.x + d(2).x, z: m3.z + d(2).z }];
  }
  function draw() {
    const s = interpolated();
    requestAnimationFrame(draw);
    if (!s) return;
    const { scale, px, pz } = frame(s);
    drawn.scale = scale;
    drawn.frame += 1;
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    // Ground.
    ctx.fillStyle = "#e8efe3";
    ctx.fillRect(0, pz(0), canvas.width, canvas.height - pz(0));
    ctx.strokeStyle = "#7a8f6a";
    ctx.beginPath(); ctx.moveTo(0, pz(0)); ctx.lineTo(canvas.width, pz(0)); ctx.stroke();
    // The reference chain, a faint ghost.
    const ghost = referenceMavs(s);
    ctx.strokeStyle = "rgba(31, 111, 235, 0.25)";
    ctx.lineWidth = 3;
    ctx.beginPath();
    ghost.forEach((g, i) => (i ? ctx.lineTo(px(g.x), pz(g.z)) : ctx.moveTo(px(g.x), pz(g.z))));
    ctx.stroke();
    // The centre's trail.
    const c = s.chain.position;
    if (!live.trail.length || live.trail.at(-1).x !== c.x || live.trail.at(-1).z !== c.z) live.trail.push({ x: c.x, z: c.z });
    while (live.trail.length > TRAIL) live.trail.shift();
    ctx.strokeStyle = "rgba(0, 0, 0, 0.25)";
    ctx.lineWidth = 1;
    ctx.beginPath();
    live.trail.forEach((t, i) => (i ? ctx.lineTo(px(t.x), pz(t.z)) : ctx.moveTo(px(t.x), pz(t.z))));
    ctx.stroke();
    // The planned swoop (dashed), the reference centre through the dip: re-drawn at each re-plan.
    drawn.path = live.path.map((p) => ({ x: px(p.x), z: pz(p.z) }));
    ctx.strokeStyle = "rgba(31, 111, 235, 0.45)";
    ctx.lineWidth = 1.5;
    ctx.setLineDash([6, 4]);
    ctx.beginPath();
    drawn.path.forEach((p, i) => (i ? ctx.lineTo(p.x, p.z) : ctx.moveTo(p.x, p.z)));
    ctx.stroke();
    ctx.setLineDash([]);
    // Where the plan meets each object still waiting (dashed rings): for a moving one, ahead of it.
    drawn.intercepts = [];
    ctx.strokeStyle = "#8d6e63";
    ctx.setLineDash([3, 3]);
    s.payloads.forEach((p, j) => {
      const at = live.intercepts[j];
      if (!p.object || !at) return;
      const [x, z] = [px(at.x), pz(at.z)];
      ctx.beginPath(); ctx.arc(x, z, 9, 0, 2 * Math.PI); ctx.stroke();
      drawn.intercepts.push({ hook: p.index, x, z });
    });
    ctx.setLineDash([]);
    // Objects waiting on the ground.
    drawn.objects = [];
    ctx.fillStyle = "#8d6e63";
    for (const p of s.payloads) {
      if (!p.object) continue;
      const [x, z] = [px(p.object.x), pz(p.object.z)];
      ctx.fillRect(x - 6, z - 6, 12, 12);
      drawn.objects.push({ hook: p.index, x, z });
    }
    // The links.
    ctx.strokeStyle = "#1d2430";
    ctx.lineWidth = 4;
    ctx.beginPath();
    s.mavs.forEach((m, i) => (i ? ctx.lineTo(px(m.position.x), pz(m.position.z)) : ctx.moveTo(px(m.position.x), pz(m.position.z))));
    ctx.stroke();
    // The payload pendulums from each link's centre, and their hooks (filled: loaded).
    drawn.payloads = [];
    s.payloads.forEach((p, j) => {
      const a = s.mavs[j].position, b = s.mavs[j + 1].position;
      const [cx, cz] = [px((a.x + b.x) / 2), pz((a.z + b.z) / 2)];
      const [x, z] = [px(p.position.x), pz(p.position.z)];
      ctx.strokeStyle = "#6b7585"; ctx.lineWidth = 1.5;
      ctx.beginPath(); ctx.moveTo(cx, cz); ctx.lineTo(x, z); ctx.stroke();
      ctx.beginPath(); ctx.arc(x, z, 6, 0, 2 * Math.PI);
      ctx.fillStyle = p.attached ? "#8d6e63" : "#fff"; ctx.fill();
      ctx.strokeStyle = "#1d2430"; ctx.stroke();
      drawn.payloads.push({ index: p.index, x, z, attached: p.attached });
    });
    // The MAVs: a bar tilted by θ_i, and the thrust vector scaled to f_i (f_max: 1.5 m).
    drawn.mavs = [];
    s.mavs.forEach((m) => {
      const [x, z] = [px(m.position.x), pz(m.position.z)];
      const th = m.attitude; // θ_i > 0 tilts the thrust forward (+x)
      const half = 0.25 * scale;
      ctx.strokeStyle = m.saturated ? "#c62828" : "#1f6feb"; ctx.lineWidth = 5;
      ctx.beginPath();
      ctx.moveTo(x - half * Math.cos(th), z - half * Math.sin(th));
      ctx.lineTo(x + half * Math.cos(th), z + half * Math.sin(th));
      ctx.stroke();
      const len = (1.5 * scale * m.thrust) / (s.thrust_limit || 1);
      ctx.strokeStyle = "#ef6c00"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(x, z); ctx.lineTo(x + len * Math.sin(th), z - len * Math.cos(th)); ctx.stroke();
      drawn.mavs.push({ index: m.index, x, z });
    });
    drawn.toCanvas = (x, z) => ({ x: px(x), z: pz(z) });
    drawn.state = { run: s.run, sim_time: s.sim_time };
  }

  // ---- plots --------------------------------------------------------------------------------
  const plots = (() => {
    const specs = [
      { title: "x and x^d, m", series: ["x", "x^d"], get: (s) => [s.chain.position.x, s.reference.position.x] },
      { title: "z and z^d, m", series: ["z", "z^d"], get: (s) => [s.chain.position.z, s.reference.position.z] },
      { title: "tracking errors e (m, rad)", series: ["e_x", "e_z", "e_Θ1", "e_Θ2", "e_Θ3"], get: errors },
      { title: "thrusts f_i against f_max, N", series: ["f1", "f2", "f3", "f4", "f_max"], get: (s) => [...s.mavs.map((m) => m.thrust), s.thrust_limit] },
      { title: "payload angles β, rad", series: ["β1", "β2", "β3"], get: (s) => s.payloads.map((p) => p.beta) },
      { title: "adaptive gains η", series: ["η_x", "η_z", "η_Θ1", "η_Θ2", "η_Θ3"], get: (s) => (s.adaptive_gains ? [s.adaptive_gains.x, s.adaptive_gains.z, ...s.adaptive_gains.theta] : [null, null, null, null, null]) },
    ];
    const colours = ["#1f6feb", "#ef6c00", "#2e7d32", "#8e24aa", "#c62828"];
    let charts = null;
    // The y range: the data's, padded by a tenth. A flat series (a constant altitude, errors that
    // are zero but for rounding) gets a tenth of its magnitude either side (at least 0.001), so
    // its ticks are distinct numbers, not "25 25 25" on a range of 1e-5.
    function span(u, min, max) {
      if (min == null || max == null || !Number.isFinite(min) || !Number.isFinite(max)) return [0, 1];
      const size = Math.max(Math.abs(min), Math.abs(max));
      const flat = max - min <= 1e-6 * Math.max(1, size);
      const pad = flat ? Math.max(0.1 * size, 1e-3) : (max - min) * 0.1;
      return [min - pad, max + pad];
    }
    const HEIGHT = 200;
    // The chart's width: its card's, inside the card's padding.
    const inner = (div) => Math.max(120, div.clientWidth - 8);
    function make() {
      charts = specs.map((spec) => {
        const div = document.createElement("div");
        $("plots").append(div);
        const series = [{ label: "t, s" }, ...spec.series.map((label, k) => ({ label, stroke: colours[k % colours.length], width: 1.5 }))];
        const chart = new uPlot({ title: spec.title, width: inner(div), height: HEIGHT, series,
          scales: { x: { time: false }, y: { range: span } }, legend: { live: false } },
          [[], ...spec.series.map(() => [])], div);
        // The card follows the window; the chart follows its card.
        new ResizeObserver(() => {
          if (Math.abs(chart.width - inner(div)) > 1) chart.setSize({ width: inner(div), height: HEIGHT });
        }).observe(div);
        return chart;
      });
    }
    let pending = false;
    return {
      update() {
        if (typeof uPlot === "undefined") return;
        if (!charts) make();
        if (pending) return;
        pending = true;
        requestAnimationFrame(() => {
          pending = false;
          const h = live.history;
          const t = h.map((s) => s.sim_time);
          charts.forEach((chart, i) => {
            const cols = specs[i].series.map(() => []);
            for (const s of h) specs[i].get(s).forEach((v, k) => cols[k].push(v));
            chart.setData([t, ...cols]);
          });
        });
      },
    };
  })();

  // ---- controls -----------------------------------------------------------------------------
  $("token").value = sessionStorage.getItem("mluas-token") || "";
  $("token").addEventListener("change", () => sessionStorage.setItem("mluas-token", $("token").value));
  async function call(method, path, body) {
    const headers = { "content-type": "application/json" };
    const token = $("token").value.trim();
    if (token) headers.authorization = `Bearer ${token}`;
    const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    const data = r.headers.get("content-type")?.includes("json") ? await r.json() : null;
    if (!r.ok) throw Object.assign(new Error(data?.detail || r.statusText), { problem: data, status: r.status });
    return data;
  }
  function control(path, body, method = "POST") {
    $("control_error").textContent = "";
    call(method, path, body)
      .then((r) => { if (replay.on) showPlayhead(r); }) // a replay answers where its playhead is
      .catch((e) => { $("control_error").textContent = `${e.status}: ${e.message}`; });
  }
  $("pause").onclick = () => control("/api/v1/sim/pause");
  $("resume").onclick = () => control("/api/v1/sim/resume");
  $("reset").onclick = () => control("/api/v1/sim/reset");
  $("step").onclick = () => control("/api/v1/sim/step", { steps: Number($("steps").value) });
  $("set_scale").onclick = () => control("/api/v1/sim/time-scale", { time_scale: Number($("time_scale").value) }, "PUT");
  $("controls").addEventListener("submit", (e) => e.preventDefault());
  document.addEventListener("keydown", (e) => {
    const typing = e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement || e.target instanceof HTMLButtonElement;
    if (e.code === "Space" && !typing && live.last) {
      e.preventDefault();
      control($("pause").disabled ? "/api/v1/sim/resume" : "/api/v1/sim/pause");
    }
  });

  // The mission form: only the fields filled in are sent; the problem's field gets its rule.
  const form = $("mission");
  async function fillMission() {
    try {
      const active = await call("GET", "/api/v1/mission");
      if (!live.intercepts.length) live.intercepts = active.objects;
      if (!live.path.length) live.path = active.swoop_path;
      const m = active.mission;
      const set = (name, v) => { const el = form.elements[name]; if (el && el.value === "") el.value = v; };
      set("object.x", m.object.x); set("object.z", m.object.z); set("cruise_speed", m.cruise_speed);
      set("altitude", m.altitude); set("dip_duration", m.dip_duration);
    } catch { /* the server is not up yet: the form stays empty */ }
  }
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    form.querySelectorAll(".error").forEach((el) => (el.textContent = ""));
    const body = {};
    const num = (name) => (form.elements[name].value === "" ? undefined : Number(form.elements[name].value));
    const [x, z] = [num("object.x"), num("object.z")];
    if (x !== undefined || z !== undefined) body.object = { x, z };
    for (const name of ["cruise_speed", "altitude", "dip_duration"]) if (num(name) !== undefined) body[name] = num(name);
    for (const name of ["trajectory", "controller"]) if (form.elements[name].value) body[name] = form.elements[name].value;
    try {
      const active = await call("POST", "/api/v1/mission", body);
      $("mission_result").textContent = "";
      $("mission_result").className = "ok";
      $("mission_result").textContent = `accepted: run ${active.run}, swoop ${active.swoop_start.toFixed(1)}–${active.swoop_end.toFixed(1)} s`;
    } catch (err) {
      const p = err.problem;
      $("mission_result").className = "error";
      $("mission_result").textContent = `${err.status}: ${err.message}`;
      const slot = p?.field && form.querySelector(`.error[data-field="${CSS.escape(p.field)}"]`);
      if (slot) slot.textContent = p.rule || p.detail;
    }
  });

  // ---- a replay: the seek bar, kept where the playhead is -------------------------------------
  const replay = { on: false, dragging: false };
  function enterReplay(r) {
    replay.on = true;
    document.body.classList.add("replay");
    $("replay").hidden = false;
    $("replay_file").textContent = r.file;
    form.querySelectorAll("input, select").forEach((el) => (el.disabled = true));
    const bar = $("seek");
    Object.assign(bar, { min: r.start_s, max: r.end_s });
    showPlayhead(r);
    bar.addEventListener("input", () => { replay.dragging = true; showPosition(Number(bar.value), r.end_s); });
    bar.addEventListener("change", () => {
      replay.dragging = false;
      control("/api/v1/replay/seek", { time_s: Number(bar.value) });
    });
    setInterval(followPlayhead, 250);
  }
  function showPosition(t, end) {
    $("replay_time").textContent = `${t.toFixed(2)} s of ${end.toFixed(2)} s`;
  }
  function showPlayhead(r) {
    if (replay.dragging) return;
    $("seek").value = r.time_s;
    showPosition(r.time_s, r.end_s);
  }
  async function followPlayhead() {
    if (replay.dragging) return;
    try {
      showPlayhead(await call("GET", "/api/v1/replay"));
    } catch { /* gone: the stream says so */ }
  }

  recall().then(connect);
  fillMission();
  requestAnimationFrame(draw);
})();
