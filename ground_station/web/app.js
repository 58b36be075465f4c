// muav live page: draws the muav.web/1 message stream (docs/web.md). No build step, no
// network beyond this page's own server. The local NED frame: north up, east right, metres.
"use strict";

(function () {
  const SCHEMA = "muav.web/1";
  const COLORS = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                  "#bcbd22", "#7f7f7f", "#393b79", "#ad494a", "#637939", "#7b4173"];
  const color = (sysid) => COLORS[(sysid - 1) % COLORS.length];
  const MAN_COLOR = "rgba(255,127,14,0.6)";  // a target manoeuvre, as the run's figures draw it
  const MAN_SHADE = "rgba(255,127,14,0.15)";
  const MODEL_COLORS = ["#1565c0", "#7b1fa2"];  // the IMM's models in hello.imm.models order
  const $ = (id) => document.getElementById(id);

  // What the page holds and what it drew: read by tests and other tools.
  const W = {
    schema: SCHEMA, hello: null, state: null, messages: 0, ended: null, connected: false,
    steps: [],            // {k, t_s, criterion, trace_P, est, truth, model_p}
    trails: new Map(),    // sysid -> {n: [], e: []}
    // view: the map's transform (centre [m], scale [px/m], canvas size [px]); overlays: what
    // the map draws over itself ({name, x0, y0, x1, y1} [px]), which the fitted view keeps clear.
    // manoeuvres, imm, scans: what their panels show (null where they do not apply).
    drawn: { aircraft: 0, ellipse: null, inset: null, criterion: [], k: -1, steps: 0, cost_sysid: null,
             cost: null, view: null, overlays: [], manoeuvres: null, imm: null, scans: null },
    stats: { latency_ms: [], draw_ms: [], frame_interval_ms: [], bytes: 0 },
  };
  window.muavWeb = W;

  const view = { e: 0, n: 0, s: 0.05, auto: true };  // centre [m], scale [px/m]; auto: fit the run until the user pans or zooms
  let dirty = true;
  let pendingSent = null;  // sent_unix_ms of the latest message not drawn yet
  let lastFrame = null;
  let sock = null;

  // ------------------------------------------------------------------ stream
  function push(arr, v, max) { arr.push(v); if (arr.length > max) arr.shift(); }

  function onMessage(ev) {
    W.stats.bytes += ev.data.length;
    const m = JSON.parse(ev.data);
    if (m.schema !== SCHEMA) { setStatus("lost", "unknown schema " + m.schema); return; }
    W.messages += 1;
    if (m.type === "hello") { onHello(m); }
    else if (m.type === "state") { onState(m); }
    else if (m.type === "end") { W.ended = m.reason; setStatus("ended", "run ended: " + m.reason); }
    dirty = true;
  }

  function onHello(h) {
    W.hello = h;
    $("run").textContent = `muav ${h.command}: ${h.scenario}, ${h.n_vehicles} aircraft, ` +
      `planner ${h.planner}, cost ${h.cost}` + (h.speed ? `, replay x${h.speed}` : "");
    $("crit-note").textContent = `${h.criterion_symbol.replace(/\$|[{}]/g, "")} ` +
      `[${h.criterion_unit}], ${h.criterion_better} is better`;
    document.body.classList.toggle("extra", !!(manoeuvres().length || h.imm ||
                                               (h.detection && !h.detection.perfect)));
    $("legend-man").hidden = !manoeuvres().length;
    $("man-panel").hidden = !manoeuvres().length;
    $("imm-panel").hidden = !h.imm;
    if (h.imm) {
      $("imm-note").textContent = `switch ${h.imm.switch_probability} per epoch`;
      $("imm").innerHTML = h.imm.models.map((m, i) =>
        `<div class="mbar" data-model="${m.name}"><span class="lbl">${m.name} ` +
        `(${m.process_noise.model} q ${m.process_noise.q})</span><span class="track">` +
        `<i style="width:0%;background:${MODEL_COLORS[i % MODEL_COLORS.length]}"></i></span>` +
        `<span class="val">-</span></div>`).join("");
    }
    const d = h.detection;
    $("scan-note").textContent = d ? `p_detect ${d.p_detect}, clutter ${d.clutter_per_epoch} per epoch` : "";
  }

  // The scenario's target manoeuvres (hello), and the one in progress at time t [s] (-1: none).
  // Not on a run told the scenario's truth is not the target's (--no-truth: real aircraft).
  function manoeuvres() { return (W.hello && W.hello.truth && W.hello.manoeuvres) || []; }
  function manoeuvreAt(t) {
    return t === null ? -1 : manoeuvres().findIndex((m) => t >= m.t_s && t <= m.end_s);
  }
  // The time every panel shows: the latest planned step's, the team's clock before one.
  function shownTime(m) { return m.estimate ? m.estimate.t_s : m.vehicle_s; }

  function onState(m) {
    if (m.first_k === 0 && W.steps.length) { W.steps = []; W.trails = new Map(); }
    for (const s of m.steps) {
      W.steps.push({ k: s.k, t_s: s.t_s, criterion: s.criterion, trace_P: s.trace_P,
                     est: s.est, truth: s.truth, model_p: s.model_p || null });
      const u = s.uav;
      for (let i = 0; i < u.sysid.length; i++) {
        let t = W.trails.get(u.sysid[i]);
        if (!t) { t = { n: [], e: [] }; W.trails.set(u.sysid[i], t); }
        t.n.push(u.north_m[i]); t.e.push(u.east_m[i]);
      }
    }
    W.state = m;
    pendingSent = m.sent_unix_ms;
    if (!W.ended) setStatus("live", "live");
    updateSelect(m);
    updateTables(m);
    updateManoeuvres(m);
    updateImm(m);
    updateScans(m);
  }

  function setStatus(cls, text) {
    const el = $("status");
    el.className = "pill " + cls;
    el.textContent = text;
  }

  // Ask the server for the cost curve of the aircraft shown only (not all of them).
  function sendSelect() {
    if (!sock || sock.readyState !== WebSocket.OPEN) return;
    const v = $("uav").value;
    sock.send(JSON.stringify({ schema: SCHEMA, type: "select", cost_sysids: v === "" ? [] : [Number(v)] }));
  }

  function connect() {
    const ws = new WebSocket(`ws://${location.host}/ws`);
    sock = ws;
    ws.onopen = () => { W.connected = true; setStatus("live", "connected"); sendSelect(); };
    ws.onmessage = onMessage;
    ws.onclose = () => {
      W.connected = false;
      if (W.ended) return;
      setStatus("lost", "disconnected: retrying");
      setTimeout(connect, 1000);
    };
  }

  // ------------------------------------------------------------------ map
  const map = $("map");
  const toX = (e) => map.width / 2 + (e - view.e) * view.s;
  const toY = (n) => map.height / 2 - (n - view.n) * view.s;

  // What the map draws over itself, in canvas pixels: the scale bar with the north arrow
  // (bottom left) and the close-up (bottom right, when shown).
  const FURNITURE = { w: 190, h: 64 };
  function insetBox() {
    const size = Math.round(Math.max(120, Math.min(260, 0.3 * Math.min(map.width, map.height))));
    const strip = 46;
    return { size, strip, x0: map.width - size - 10, y0: map.height - size - 10 };
  }
  function overlays() {
    const out = [{ name: "scale", x0: 0, y0: map.height - FURNITURE.h, x1: FURNITURE.w, y1: map.height }];
    const est = W.state && W.state.estimate;
    if ($("closeup").checked && est && est.north_m !== null) {
      const b = insetBox();
      out.push({ name: "close-up", x0: b.x0 - 6, y0: b.y0 - b.strip - 6, x1: map.width, y1: map.height });
    }
    return out;
  }

  // Rectangles of the canvas that no overlay covers: every box between the canvas's and the
  // overlays' edges that meets none of them (a handful of overlays: a few hundred boxes).
  function freeRects(obs) {
    const xs = [0, map.width], ys = [0, map.height];
    for (const o of obs) { xs.push(o.x0, o.x1); ys.push(o.y0, o.y1); }
    const ux = [...new Set(xs.map((v) => Math.min(map.width, Math.max(0, v))))].sort((a, b) => a - b);
    const uy = [...new Set(ys.map((v) => Math.min(map.height, Math.max(0, v))))].sort((a, b) => a - b);
    const out = [];
    for (let i = 0; i < ux.length; i++) for (let j = i + 1; j < ux.length; j++) {
      for (let k = 0; k < uy.length; k++) for (let l = k + 1; l < uy.length; l++) {
        const r = { x0: ux[i], x1: ux[j], y0: uy[k], y1: uy[l] };
        if (!obs.some((o) => o.x0 < r.x1 && r.x0 < o.x1 && o.y0 < r.y1 && r.y0 < o.y1)) out.push(r);
      }
    }
    return out;
  }

  // What the fitted view must show, in groups that share a margin around each point [px]
  // (l, r, t, b): marks (base, trails, estimate and its velocity arrow, truth) and the
  // aircraft now (body, commanded-heading line, label on the right). Each group keeps its
  // points and their extent (lo, hi) along east and along -north (screen y grows south).
  function fitGroups() {
    const group = (pad) => ({ n: [], e: [], ...pad,
                              lo: { e: Infinity, s: Infinity }, hi: { e: -Infinity, s: -Infinity } });
    const add = (g, n, e) => {
      if (n === null || e === null) return;
      g.n.push(n); g.e.push(e);
      g.lo.e = Math.min(g.lo.e, e); g.hi.e = Math.max(g.hi.e, e);
      g.lo.s = Math.min(g.lo.s, -n); g.hi.s = Math.max(g.hi.s, -n);
    };
    const marks = group({ l: 12, r: 12, t: 12, b: 12 });
    add(marks, 0, 0);
    for (const t of W.trails.values()) for (let i = 0; i < t.n.length; i++) add(marks, t.n[i], t.e[i]);
    for (const st of W.steps) {
      if (st.est) add(marks, st.est[0], st.est[1]);
      if (st.truth) add(marks, st.truth[0], st.truth[1]);
    }
    for (const h of (W.state && W.state.track ? W.state.track.hypotheses : [])) {
      add(marks, h.north_m, h.east_m);
    }
    const est = W.state && W.state.estimate;
    if (est && est.north_m !== null) {
      add(marks, est.north_m, est.east_m);
      add(marks, est.north_m + 60 * est.vn_mps, est.east_m + 60 * est.ve_mps);
      if (est.truth) add(marks, est.truth.north_m, est.truth.east_m);
    }
    const planes = group({ l: 32, r: 32, t: 32, b: 32 });
    const ctx = map.getContext("2d");
    ctx.font = "11px system-ui";
    for (const a of (W.state ? W.state.aircraft : [])) {
      if (a.north_m === null) continue;
      add(planes, a.north_m, a.east_m);
      planes.r = Math.max(planes.r, 10 + ctx.measureText(aircraftLabel(a)).width);
    }
    return [marks, planes].filter((g) => g.n.length);
  }

  // The largest scale, and the offset, at which every group's extent along axis `key`, with
  // its margins `pads` (before, after), fits in [lo, hi] (screen = offset + v * scale).
  function fitAxis(groups, key, pads, lo, hi) {
    let s = Infinity;
    for (const ga of groups) for (const gb of groups) {
      const room = hi - lo - ga[pads[0]] - gb[pads[1]], d = gb.hi[key] - ga.lo[key];
      if (room <= 0) s = 0;
      else if (d > 0) s = Math.min(s, room / d);
    }
    return { s, place: (sc) => {
      let a = -Infinity, b = Infinity;
      for (const g of groups) {
        a = Math.max(a, lo + g[pads[0]] - g.lo[key] * sc);
        b = Math.min(b, hi - g[pads[1]] - g.hi[key] * sc);
      }
      return (a + b) / 2;
    } };
  }

  // Fit the run into the canvas clear of the overlays: the whole canvas when nothing then
  // falls under an overlay, else the clear rectangle that shows it largest.
  function fit() {
    const groups = fitGroups(), obs = overlays();
    const cands = [{ x0: 0, x1: map.width, y0: 0, y1: map.height, check: true }, ...freeRects(obs)];
    let best = null;
    for (const r of cands) {
      const fx = fitAxis(groups, "e", ["l", "r"], r.x0, r.x1), fy = fitAxis(groups, "s", ["t", "b"], r.y0, r.y1);
      const sc = Math.min(fx.s, fy.s, Math.min(r.x1 - r.x0, r.y1 - r.y0) / 575);  // a field of at least ~500 m
      if (!(sc > 0) || (best && sc <= best.s)) continue;
      const u = fx.place(sc), v = fy.place(sc);  // X = u + e s, Y = v - n s
      if (r.check && groups.some((g) => g.n.some((n, i) => {
        const x = u + g.e[i] * sc, y = v - n * sc;
        return obs.some((o) => x + g.r > o.x0 && x - g.l < o.x1 && y + g.b > o.y0 && y - g.t < o.y1);
      }))) continue;
      best = { s: sc, u, v };
    }
    if (best) {
      view.s = best.s;
      view.e = (map.width / 2 - best.u) / best.s;
      view.n = (best.v - map.height / 2) / best.s;
    }
    dirty = true;
  }

  function niceLength(m) {
    const p = Math.pow(10, Math.floor(Math.log10(m)));
    for (const f of [5, 2, 1]) if (f * p <= m) return f * p;
    return p;
  }

  function arrow(ctx, x, y, dx, dy, head) {
    ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x + dx, y + dy); ctx.stroke();
    const a = Math.atan2(dy, dx);
    ctx.beginPath();
    ctx.moveTo(x + dx, y + dy);
    ctx.lineTo(x + dx - head * Math.cos(a - 0.4), y + dy - head * Math.sin(a - 0.4));
    ctx.lineTo(x + dx - head * Math.cos(a + 0.4), y + dy - head * Math.sin(a + 0.4));
    ctx.closePath(); ctx.fill();
  }

  function drawMap() {
    const ctx = map.getContext("2d");
    const Wd = map.width, H = map.height;
    ctx.clearRect(0, 0, Wd, H);
    const st = W.state;
    const est = st && st.estimate;
    if ($("follow").checked && est && est.north_m !== null) { view.n = est.north_m; view.e = est.east_m; }
    // Grid: lines at the scale bar's spacing.
    const bar = niceLength(120 / view.s);
    ctx.strokeStyle = "#eee"; ctx.lineWidth = 1;
    const e0 = view.e - Wd / 2 / view.s, e1 = view.e + Wd / 2 / view.s;
    const n0 = view.n - H / 2 / view.s, n1 = view.n + H / 2 / view.s;
    ctx.beginPath();
    for (let e = Math.ceil(e0 / bar) * bar; e < e1; e += bar) { ctx.moveTo(toX(e), 0); ctx.lineTo(toX(e), H); }
    for (let n = Math.ceil(n0 / bar) * bar; n < n1; n += bar) { ctx.moveTo(0, toY(n)); ctx.lineTo(Wd, toY(n)); }
    ctx.stroke();
    // Base.
    ctx.fillStyle = "#000"; ctx.fillRect(toX(0) - 5, toY(0) - 5, 10, 10);
    // Trails.
    ctx.lineWidth = 1.2;
    for (const [sysid, t] of W.trails) {
      ctx.strokeStyle = color(sysid); ctx.globalAlpha = 0.6;
      ctx.beginPath();
      for (let i = 0; i < t.n.length; i++) {
        const x = toX(t.e[i]), y = toY(t.n[i]);
        if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
      }
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
    // Target: truth and estimate trails.
    const trail = (key, col) => {
      ctx.strokeStyle = col; ctx.lineWidth = 1.5; ctx.beginPath();
      let first = true;
      for (const s of W.steps) {
        const v = s[key];
        if (!v || v[0] === null) { first = true; continue; }
        const x = toX(v[1]), y = toY(v[0]);
        if (first) ctx.moveTo(x, y); else ctx.lineTo(x, y);
        first = false;
      }
      ctx.stroke();
    };
    // The truth's manoeuvres: a wide orange band under its trail, as in trajectories.png.
    let manPts = 0;
    ctx.strokeStyle = MAN_COLOR; ctx.lineWidth = 6; ctx.lineCap = "round"; ctx.lineJoin = "round";
    for (const mv of manoeuvres()) {
      ctx.beginPath();
      let first = true;
      for (const s of W.steps) {
        const v = s.truth;
        if (!v || v[0] === null || s.t_s < mv.t_s || s.t_s > mv.end_s) { first = true; continue; }
        const x = toX(v[1]), y = toY(v[0]);
        if (first) { ctx.moveTo(x, y); ctx.lineTo(x, y); } else ctx.lineTo(x, y);
        first = false;
        manPts += 1;
      }
      ctx.stroke();
    }
    ctx.lineCap = "butt"; ctx.lineJoin = "miter";
    if (W.drawn.manoeuvres) W.drawn.manoeuvres.trail_points = manPts;
    trail("truth", "#2e7d32");
    trail("est", "rgba(211,47,47,0.55)");
    let ellipse = null;
    if (est && est.north_m !== null) {
      const x = toX(est.east_m), y = toY(est.north_m);
      const el = est.ellipse95;
      if (el && el.semi_major_m !== null) {
        // orientation_rad: major axis from north towards east; screen angle of that axis.
        const rot = Math.atan2(-Math.cos(el.orientation_rad), Math.sin(el.orientation_rad));
        ctx.strokeStyle = "#d32f2f"; ctx.fillStyle = "rgba(211,47,47,0.12)"; ctx.lineWidth = 1.5;
        ctx.beginPath();
        // True scale: at the default view of a kilometre field it is sub-pixel (the close-up shows it).
        ctx.ellipse(x, y, el.semi_major_m * view.s, el.semi_minor_m * view.s, rot, 0, 2 * Math.PI);
        ctx.fill(); ctx.stroke();
        ellipse = { north_m: est.north_m, east_m: est.east_m, semi_major_m: el.semi_major_m,
                    semi_minor_m: el.semi_minor_m, orientation_rad: el.orientation_rad, k: est.k,
                    semi_major_px: el.semi_major_m * view.s, semi_minor_px: el.semi_minor_m * view.s };
      }
      ctx.fillStyle = "#d32f2f"; ctx.strokeStyle = "#d32f2f";
      ctx.beginPath(); ctx.arc(x, y, 4, 0, 2 * Math.PI); ctx.fill();
      arrow(ctx, x, y, est.ve_mps * 60 * view.s, -est.vn_mps * 60 * view.s, 7);
      const tr = est.truth;
      if (tr && tr.north_m !== null) {
        const tx = toX(tr.east_m), ty = toY(tr.north_m);
        ctx.strokeStyle = "#2e7d32"; ctx.lineWidth = 2;
        ctx.beginPath(); ctx.moveTo(tx - 5, ty - 5); ctx.lineTo(tx + 5, ty + 5);
        ctx.moveTo(tx + 5, ty - 5); ctx.lineTo(tx - 5, ty + 5); ctx.stroke();
      }
    }
    W.drawn.ellipse = ellipse;
    // Every target hypothesis while more than one lives: a dashed 95% ellipse (at least a
    // 6 px ring), its velocity and its probability, so an ambiguous track shows as one.
    const hyps = st && st.track ? st.track.hypotheses : [];
    W.drawn.hypotheses = [];
    if (hyps.length > 1) {
      ctx.setLineDash([5, 3]); ctx.lineWidth = 1.5; ctx.font = "11px system-ui";
      for (const [i, h] of hyps.entries()) {
        if (h.north_m === null) continue;
        const x = toX(h.east_m), y = toY(h.north_m);
        const el = h.ellipse95;
        const col = i === 0 ? "#d32f2f" : "#7b1fa2";
        ctx.strokeStyle = col; ctx.fillStyle = col;
        ctx.beginPath();
        if (el && el.semi_major_m !== null && el.semi_major_m * view.s > 6) {
          const rot = Math.atan2(-Math.cos(el.orientation_rad), Math.sin(el.orientation_rad));
          ctx.ellipse(x, y, el.semi_major_m * view.s, el.semi_minor_m * view.s, rot, 0, 2 * Math.PI);
        } else {
          ctx.arc(x, y, 6, 0, 2 * Math.PI);
        }
        ctx.stroke();
        arrow(ctx, x, y, h.ve_mps * 60 * view.s, -h.vn_mps * 60 * view.s, 6);
        const label = `H${h.id} ${(h.probability * 100).toFixed(h.probability < 0.1 ? 1 : 0)}%`;
        ctx.fillText(label, x + 9, y + 14);
        W.drawn.hypotheses.push({ id: h.id, probability: h.probability, x, y, label });
      }
      ctx.setLineDash([]);
    }
    // Aircraft: body along its heading, dashed commanded heading, label.
    let drawnAircraft = 0;
    for (const a of (st ? st.aircraft : [])) {
      if (a.north_m === null) continue;
      const x = toX(a.east_m), y = toY(a.north_m);
      const h = a.heading_rad, c = a.cmd_heading_rad;
      ctx.strokeStyle = "#555"; ctx.lineWidth = 1; ctx.setLineDash([4, 3]);
      if (c !== null) {
        ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x + 30 * Math.sin(c), y - 30 * Math.cos(c)); ctx.stroke();
      }
      ctx.setLineDash([]);
      ctx.save(); ctx.translate(x, y); ctx.rotate(h);
      ctx.fillStyle = a.live ? color(a.sysid) : "#bbb";
      ctx.beginPath(); ctx.moveTo(0, -9); ctx.lineTo(6, 7); ctx.lineTo(0, 3); ctx.lineTo(-6, 7); ctx.closePath();
      ctx.fill();
      ctx.restore();
      ctx.fillStyle = "#222"; ctx.font = "11px system-ui";
      ctx.fillText(aircraftLabel(a), x + 8, y - 6);
      drawnAircraft += 1;
    }
    W.drawn.aircraft = drawnAircraft;
    map.dataset.aircraftCount = String(drawnAircraft);
    map.dataset.step = String(est ? est.k : -1);
    // North arrow and scale bar, in the bottom-left box the fitted view keeps clear; the
    // bar is at most 120 px (niceLength).
    const bx = 40, by = H - 18, bw = bar * view.s;
    ctx.fillStyle = "#000"; ctx.strokeStyle = "#000"; ctx.lineWidth = 2;
    ctx.font = "12px system-ui";
    arrow(ctx, 18, H - 12, 0, -36, 8);
    ctx.fillText("N", 24, H - 40);
    ctx.beginPath(); ctx.moveTo(bx, by); ctx.lineTo(bx + bw, by);
    ctx.moveTo(bx, by - 5); ctx.lineTo(bx, by + 5); ctx.moveTo(bx + bw, by - 5); ctx.lineTo(bx + bw, by + 5); ctx.stroke();
    ctx.fillText(bar >= 1000 ? `${bar / 1000} km` : `${bar} m`, bx + 4, by - 7);
    // The step shown everywhere is the latest planned step's k (estimate, close-up, cost).
    $("mapstatus").textContent = st ? `t = ${st.vehicle_s === null ? "-" : st.vehicle_s.toFixed(1)} s  ` +
      `step ${est ? est.k : "-"}  clock ${st.clock || "-"}` : "";
    W.drawn.inset = $("closeup").checked && est && est.north_m !== null ? drawInset(ctx, est) : null;
    W.drawn.view = { e: view.e, n: view.n, s: view.s, width: Wd, height: H };
    W.drawn.overlays = overlays();
  }

  function aircraftLabel(a) {
    // Labels shortened to the sysid above 16 aircraft.
    const many = W.state && W.state.aircraft.length > 16;
    return String(a.sysid) + (many ? "" : ` ${a.live ? a.mode : "silent"}` +
      (a.phase && a.phase !== "ready" ? ` (${a.phase})` : ""));
  }

  // Close-up of the estimate (bottom right of the map): a text strip above a square at its own
  // scale, chosen so that the 95% ellipse (or the truth, up to 3 semi-major axes away) fills
  // about 70% of the half-width.
  function drawInset(ctx, est) {
    const { size, strip, x0, y0 } = insetBox(), half = size / 2;
    const cx = x0 + half, cy = y0 + half;
    const el = est.ellipse95, tr = est.truth;
    const a = el && el.semi_major_m !== null ? el.semi_major_m : null;
    const err = tr && tr.north_m !== null ? Math.hypot(est.north_m - tr.north_m, est.east_m - tr.east_m) : null;
    let ref = a !== null && a > 0 ? a : (err !== null && err > 0 ? err : 1);
    if (err !== null && a !== null && a > 0) ref = Math.max(a, Math.min(err, 3 * a));
    const s = 0.7 * half / ref;  // px per m
    ctx.save();
    ctx.fillStyle = "#fff"; ctx.strokeStyle = "#607d8b"; ctx.lineWidth = 1;
    ctx.fillRect(x0, y0 - strip, size, size + strip);
    ctx.strokeRect(x0 + 0.5, y0 - strip + 0.5, size - 1, size + strip - 1);
    ctx.beginPath(); ctx.moveTo(x0, y0 + 0.5); ctx.lineTo(x0 + size, y0 + 0.5); ctx.stroke();
    ctx.beginPath(); ctx.rect(x0 + 1, y0 + 1, size - 2, size - 2); ctx.clip();
    const bar = niceLength(0.3 * size / s);
    // Grid at the bar's spacing, anchored to the NED frame so it moves with the estimate.
    ctx.strokeStyle = "#eee"; ctx.beginPath();
    for (let e = Math.ceil((est.east_m - half / s) / bar) * bar; e < est.east_m + half / s; e += bar) {
      const x = cx + (e - est.east_m) * s; ctx.moveTo(x, y0); ctx.lineTo(x, y0 + size);
    }
    for (let n = Math.ceil((est.north_m - half / s) / bar) * bar; n < est.north_m + half / s; n += bar) {
      const y = cy - (n - est.north_m) * s; ctx.moveTo(x0, y); ctx.lineTo(x0 + size, y);
    }
    ctx.stroke();
    const out = { size_px: size, centre_px: [cx, cy], scale_px_per_m: s, bar_m: bar, k: est.k,
                  semi_major_px: null, semi_minor_px: null, rot: null, error_m: err, truth_px: null };
    if (a !== null) {
      const rot = Math.atan2(-Math.cos(el.orientation_rad), Math.sin(el.orientation_rad));
      ctx.strokeStyle = "#d32f2f"; ctx.fillStyle = "rgba(211,47,47,0.12)"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.ellipse(cx, cy, a * s, el.semi_minor_m * s, rot, 0, 2 * Math.PI);
      ctx.fill(); ctx.stroke();
      out.semi_major_px = a * s; out.semi_minor_px = el.semi_minor_m * s; out.rot = rot;
    }
    ctx.fillStyle = "#d32f2f"; ctx.beginPath(); ctx.arc(cx, cy, 3, 0, 2 * Math.PI); ctx.fill();
    // Velocity: its direction only (a metre-scale view), with the speed written beside it.
    const sp = Math.hypot(est.vn_mps, est.ve_mps);
    if (sp > 0) {
      const L = 0.45 * half, ux = est.ve_mps / sp, uy = -est.vn_mps / sp;
      ctx.strokeStyle = "#37474f"; ctx.fillStyle = "#37474f"; ctx.lineWidth = 1.5; ctx.setLineDash([5, 3]);
      ctx.beginPath(); ctx.moveTo(cx, cy); ctx.lineTo(cx + L * ux, cy + L * uy); ctx.stroke(); ctx.setLineDash([]);
      arrow(ctx, cx + (L - 1) * ux, cy + (L - 1) * uy, ux, uy, 8);
      ctx.font = "11px system-ui";
      ctx.fillText(`${sp.toFixed(1)} m/s`, cx + L * ux + (ux >= 0 ? 4 : -48), cy + L * uy + (uy >= 0 ? 12 : -4));
    }
    if (err !== null) {
      // The truth: a green cross, or an arrow at the border towards it when it lies outside.
      let dx = (tr.east_m - est.east_m) * s, dy = -(tr.north_m - est.north_m) * s;
      const lim = half - 10, m = Math.max(Math.abs(dx), Math.abs(dy));
      ctx.strokeStyle = "#2e7d32"; ctx.fillStyle = "#2e7d32"; ctx.lineWidth = 2;
      if (m > lim) {
        dx *= lim / m; dy *= lim / m;
        arrow(ctx, cx + dx * 0.8, cy + dy * 0.8, dx * 0.2, dy * 0.2, 7);
      } else {
        ctx.beginPath(); ctx.moveTo(cx + dx - 5, cy + dy - 5); ctx.lineTo(cx + dx + 5, cy + dy + 5);
        ctx.moveTo(cx + dx + 5, cy + dy - 5); ctx.lineTo(cx + dx - 5, cy + dy + 5); ctx.stroke();
      }
      out.truth_px = [cx + dx, cy + dy];
    }
    ctx.restore();
    // Labels: title, error, axes; scale bar bottom left of the panel.
    ctx.fillStyle = "#222"; ctx.font = "bold 11px system-ui";
    ctx.fillText("estimate close-up", x0 + 6, y0 - strip + 14);
    ctx.font = "11px system-ui";
    if (a !== null) ctx.fillText(`95% ellipse ${fmtNum(a)} x ${fmtNum(el.semi_minor_m)} m`, x0 + 6, y0 - strip + 28);
    if (err !== null) { ctx.fillStyle = "#2e7d32"; ctx.fillText(`truth: error ${fmtLen(err)} m`, x0 + 6, y0 - strip + 42); }
    ctx.strokeStyle = "#000"; ctx.fillStyle = "#000"; ctx.lineWidth = 2;
    const bx = x0 + 8, by = y0 + size - 10, bw = bar * s;
    ctx.beginPath(); ctx.moveTo(bx, by); ctx.lineTo(bx + bw, by);
    ctx.moveTo(bx, by - 4); ctx.lineTo(bx, by + 4); ctx.moveTo(bx + bw, by - 4); ctx.lineTo(bx + bw, by + 4); ctx.stroke();
    ctx.fillText(bar >= 1000 ? `${bar / 1000} km` : `${+bar.toPrecision(3)} m`, bx + 3, by - 6);
    return out;
  }

  // A duration [ms] to two significant digits (three from 100 ms): what a reader compares.
  function fmtMs(v) {
    if (v === null || !isFinite(v)) return "-";
    return Math.abs(v) >= 100 ? v.toFixed(0) : String(Number(v.toPrecision(2)));
  }

  function fmtLen(m) { return m >= 100 ? m.toFixed(0) : m >= 1 ? m.toFixed(2) : m.toPrecision(2); }

  // ------------------------------------------------------------------ plots
  function axes(ctx, w, h, pad, x0, x1, y0, y1, xl, fmt) {
    ctx.strokeStyle = "#999"; ctx.lineWidth = 1; ctx.fillStyle = "#444"; ctx.font = "10px system-ui";
    ctx.strokeRect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
    ctx.fillText(fmt(y1), 2, pad.t + 8); ctx.fillText(fmt(y0), 2, h - pad.b);
    ctx.fillText(xl(x0), pad.l, h - 3);
    const s = xl(x1); ctx.fillText(s, w - pad.r - ctx.measureText(s).width, h - 3);
  }

  function fmtNum(v) {
    if (v === null || !isFinite(v)) return "-";
    const a = Math.abs(v);
    return a !== 0 && (a >= 1e5 || a < 1e-2) ? v.toExponential(3) : v.toPrecision(5);
  }

  function range(vals) {
    let lo = Infinity, hi = -Infinity;
    for (const v of vals) if (v !== null && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (!isFinite(lo)) return [0, 1];
    if (hi - lo < 1e-12 * Math.max(1, Math.abs(hi))) { lo -= 0.5 * Math.abs(lo || 1) * 1e-3; hi += 0.5 * Math.abs(hi || 1) * 1e-3; }
    return [lo, hi];
  }

  function sizeCanvas(c) {
    const r = c.getBoundingClientRect();
    const w = Math.max(50, Math.round(r.width)), h = Math.max(50, Math.round(r.height));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; return true; }
    return false;
  }

  function drawCriterion() {
    const c = $("crit"), ctx = c.getContext("2d");
    ctx.clearRect(0, 0, c.width, c.height);
    const pad = { l: 58, r: 6, t: 6, b: 16 };
    const pts = W.steps.filter((s) => s.criterion !== null);
    W.drawn.criterion = pts.map((s) => s.criterion);
    if (!pts.length) return;
    const t0 = pts[0].t_s, t1 = Math.max(pts[pts.length - 1].t_s, t0 + 1e-9);
    const [y0, y1] = range(pts.map((s) => s.criterion));
    axes(ctx, c.width, c.height, pad, t0, t1, y0, y1, (t) => `${t.toFixed(0)} s`, fmtNum);
    const X = (t) => pad.l + (t - t0) / (t1 - t0) * (c.width - pad.l - pad.r);
    const Y = (v) => c.height - pad.b - (v - y0) / (y1 - y0) * (c.height - pad.t - pad.b);
    if (W.drawn.manoeuvres) W.drawn.manoeuvres.crit_bands = shade(ctx, c, pad, t0, t1, X);
    ctx.strokeStyle = "#1565c0"; ctx.lineWidth = 1.5; ctx.beginPath();
    pts.forEach((s, i) => { if (i === 0) ctx.moveTo(X(s.t_s), Y(s.criterion)); else ctx.lineTo(X(s.t_s), Y(s.criterion)); });
    ctx.stroke();
  }

  // The manoeuvres on a time axis [t0, t1]: shaded bands; returns the ones drawn, in px.
  function shade(ctx, c, pad, t0, t1, X) {
    const out = [];
    ctx.fillStyle = MAN_SHADE;
    for (const m of manoeuvres()) {
      const a = Math.max(m.t_s, t0), b = Math.min(m.end_s, t1);
      if (b < a) continue;
      const x0 = X(a), x1 = Math.max(X(b), x0 + 1);
      ctx.fillRect(x0, pad.t, x1 - x0, c.height - pad.t - pad.b);
      out.push({ t_s: m.t_s, end_s: m.end_s, x0, x1 });
    }
    return out;
  }

  // Each IMM model's probability over time (0 to 1), the manoeuvres shaded.
  function drawImm() {
    const c = $("immplot"), ctx = c.getContext("2d");
    ctx.clearRect(0, 0, c.width, c.height);
    const h = W.hello && W.hello.imm;
    if (!h || !W.drawn.imm) return;
    const pts = W.steps.filter((s) => s.model_p);
    W.drawn.imm.series = pts.length;
    if (!pts.length) return;
    const pad = { l: 58, r: 6, t: 4, b: 14 };
    const t0 = pts[0].t_s, t1 = Math.max(pts[pts.length - 1].t_s, t0 + 1e-9);
    axes(ctx, c.width, c.height, pad, t0, t1, 0, 1, (t) => `${t.toFixed(0)} s`, (v) => `p ${v}`);
    const X = (t) => pad.l + (t - t0) / (t1 - t0) * (c.width - pad.l - pad.r);
    const Y = (v) => c.height - pad.b - v * (c.height - pad.t - pad.b);
    W.drawn.imm.bands = shade(ctx, c, pad, t0, t1, X);
    h.models.forEach((_, j) => {
      ctx.strokeStyle = MODEL_COLORS[j % MODEL_COLORS.length]; ctx.lineWidth = 1.5; ctx.beginPath();
      pts.forEach((s, i) => {
        const v = s.model_p[j];
        if (v === null || v === undefined) return;
        if (i === 0) ctx.moveTo(X(s.t_s), Y(v)); else ctx.lineTo(X(s.t_s), Y(v));
      });
      ctx.stroke();
    });
  }

  function drawCost() {
    const c = $("cost"), ctx = c.getContext("2d");
    ctx.clearRect(0, 0, c.width, c.height);
    const cc = W.state && W.state.cost_curves;
    const note = $("cost-note");
    W.drawn.cost_sysid = null;
    W.drawn.cost = null;
    if (!cc || !cc.sysids.length) { note.textContent = "no planned step yet"; return; }
    const want = Number($("uav").value);
    const a = cc.aircraft.find((x) => x.sysid === want);
    if (!a) { note.textContent = `aircraft ${want}: its curve comes with the next update`; return; }
    W.drawn.cost_sysid = a.sysid;
    const grid = cc.heading_grid_rad;
    const vals = a.value.slice();
    if (a.samples) vals.push(...a.samples.value);
    if (a.chosen_value !== null) vals.push(a.chosen_value);
    const [y0, y1] = range(vals);
    const pad = { l: 58, r: 6, t: 6, b: 16 };
    // Headings in degrees on the plot's own 0-360 axis (the stream's (-pi, pi] wrapped).
    const deg360 = (r) => Math.round(((r * 180 / Math.PI) % 360 + 360) % 360) % 360;
    const deg = (r) => `${(r * 180 / Math.PI).toFixed(0)}°`;
    axes(ctx, c.width, c.height, pad, 0, 2 * Math.PI, y0, y1, deg, fmtNum);
    const X = (r) => pad.l + (((r % (2 * Math.PI)) + 2 * Math.PI) % (2 * Math.PI)) / (2 * Math.PI) * (c.width - pad.l - pad.r);
    const Y = (v) => c.height - pad.b - (v - y0) / (y1 - y0) * (c.height - pad.t - pad.b);
    ctx.strokeStyle = "#333"; ctx.lineWidth = 1.5; ctx.beginPath();
    let first = true;
    for (let i = 0; i <= grid.length; i++) {
      const j = i % grid.length, v = a.value[j];
      if (v === null) { first = true; continue; }
      const x = i === grid.length ? X(2 * Math.PI - 1e-9) : X(grid[j]);
      if (first) ctx.moveTo(x, Y(v)); else ctx.lineTo(x, Y(v));
      first = false;
    }
    ctx.stroke();
    if (a.fit) {
      ctx.strokeStyle = "#ef6c00"; ctx.setLineDash([4, 3]); ctx.beginPath();
      for (let i = 0; i <= 120; i++) {
        const r = i / 120 * 2 * Math.PI, v = a.fit.alpha * Math.cos(r + a.fit.theta_rad) + a.fit.beta;
        const x = pad.l + i / 120 * (c.width - pad.l - pad.r);
        if (i === 0) ctx.moveTo(x, Y(v)); else ctx.lineTo(x, Y(v));
      }
      ctx.stroke(); ctx.setLineDash([]);
    }
    if (a.samples) {
      ctx.fillStyle = "#ef6c00";
      a.samples.heading_rad.forEach((r, i) => {
        const v = a.samples.value[i];
        if (v !== null) { ctx.beginPath(); ctx.arc(X(r), Y(v), 3.5, 0, 2 * Math.PI); ctx.fill(); }
      });
    }
    ctx.strokeStyle = "#999"; ctx.setLineDash([2, 2]);
    ctx.beginPath(); ctx.moveTo(X(a.held_rad), pad.t); ctx.lineTo(X(a.held_rad), c.height - pad.b); ctx.stroke();
    ctx.setLineDash([]);
    if (a.chosen_rad !== null && a.chosen_value !== null) {
      ctx.strokeStyle = "#c62828"; ctx.lineWidth = 1.5;
      ctx.beginPath(); ctx.moveTo(X(a.chosen_rad), pad.t); ctx.lineTo(X(a.chosen_rad), c.height - pad.b); ctx.stroke();
      ctx.fillStyle = "#c62828"; ctx.beginPath(); ctx.arc(X(a.chosen_rad), Y(a.chosen_value), 4.5, 0, 2 * Math.PI); ctx.fill();
    }
    const chosen = a.chosen_rad === null ? null : deg360(a.chosen_rad);
    W.drawn.cost = { sysid: a.sysid, k: cc.k, axis_deg: [0, 360], chosen_deg: chosen,
                     plot_px: [pad.l, c.width - pad.r] };
    note.textContent = `aircraft ${a.sysid} at step ${cc.k} (t = ${cc.t_s} s): curve (black), ` +
      (a.samples ? "ML samples and fit (orange), " : "") +
      `held heading (grey), commanded ${chosen === null ? "-" : chosen + "°"} (red)`;
  }

  // ------------------------------------------------------------------ tables
  function updateSelect(m) {
    const sel = $("uav");
    const ids = m.cost_curves ? m.cost_curves.sysids : [];
    if (sel.options.length === ids.length && ids.every((s, i) => Number(sel.options[i].value) === s)) return;
    const keep = sel.value;
    sel.innerHTML = ids.map((s) => `<option value="${s}">aircraft ${s}</option>`).join("");
    if (ids.map(String).includes(keep)) sel.value = keep;
    if (sel.value !== keep) sendSelect();
  }

  function updateTables(m) {
    const e = m.estimate;
    const tk = m.track;
    const trackLine = !tk ? "" : (tk.status === "ambiguous"
      ? `track ambiguous: ${tk.hypotheses.length} hypotheses, ` +
        tk.hypotheses.map((h) => `H${h.id} ${(h.probability * 100).toFixed(1)}%`).join(", ")
      : `track ${tk.status}` + (tk.confirmed_at_s !== null ? ` (first confirmed at ${tk.confirmed_at_s} s)` : "")) + "\n";
    $("est").dataset.track = tk ? tk.status : "";
    $("est").textContent = trackLine + (e ? (
      `step ${e.k}  t = ${e.t_s} s  trace P = ${fmtNum(e.trace_P)}\n` +
      `N ${fmtNum(e.north_m)} m  E ${fmtNum(e.east_m)} m  vN ${fmtNum(e.vn_mps)} m/s  vE ${fmtNum(e.ve_mps)} m/s\n` +
      `95% ellipse ${fmtNum(e.ellipse95.semi_major_m)} x ${fmtNum(e.ellipse95.semi_minor_m)} m at ` +
      `${e.ellipse95.orientation_rad === null ? "-" : (e.ellipse95.orientation_rad * 180 / Math.PI).toFixed(1)}°` +
      (e.truth ? `\nerror ${Math.hypot(e.north_m - e.truth.north_m, e.east_m - e.truth.east_m).toFixed(1)} m` : "")
    ) : "no estimate yet");
    const c = m.counters;
    let s = m.links.map((l, i) => {
      const rej = Object.entries(l.rejected).filter(([, v]) => v > 0).map(([k, v]) => `${k} ${v}`).join(", ");
      return `link ${i} ${l.url}  ${l.signing ? "signed" : "unsigned"}  rx ${l.rx_packets} tx ${l.tx_packets}` +
        (rej ? `  rejected: ${rej}` : "");
    }).join("\n");
    s += `\nradar ${c.radar}  stale ${c.stale}  duplicates ${c.duplicates}  bad ${c.bad_radar}  ` +
      `not ready ${c.not_ready}  retries ${c.retries}  plan ${fmtMs(m.planner_ms)} ms`;
    if (m.warnings.length) s += "\nwarning: " + m.warnings[m.warnings.length - 1];
    $("links").textContent = s;
    const rows = m.aircraft.map((a) =>
      `<tr class="${a.live ? "" : "silent"} ${a.degraded ? "degraded" : ""}"><td>${a.sysid}</td>` +
      `<td>${a.live ? a.mode : "silent"}</td><td>${a.phase || "-"}</td><td>${a.link === null ? "-" : a.link}</td>` +
      `<td>${a.rate_hz === null ? "-" : a.rate_hz}</td><td>${a.packets}</td><td>${a.radar}</td>` +
      `<td>${a.drops}</td><td>${a.rejoins}</td><td>${a.retries}</td></tr>`).join("");
    $("team").innerHTML = "<tr><th>id</th><th>mode</th><th>bring-up</th><th>link</th><th>pkt/s</th>" +
      "<th>pkts</th><th>radar</th><th>drops</th><th>rejoins</th><th>retries</th></tr>" + rows;
  }

  // The manoeuvres' table: the one in progress at the step shown highlighted.
  function updateManoeuvres(m) {
    const list = manoeuvres();
    if (!list.length) { W.drawn.manoeuvres = null; return; }
    const t = shownTime(m), at = manoeuvreAt(t);
    const what = (mv) => [
      mv.turn_rate_dps ? `turn ${Math.abs(mv.turn_rate_dps)}°/s ${mv.turn_rate_dps > 0 ? "right" : "left"} ` +
        `(${Math.abs(+(mv.turn_rate_dps * mv.duration_s).toFixed(1))}°)` : "",
      mv.accel_mps2 ? `accel ${mv.accel_mps2} m/s² (${mv.accel_mps2 > 0 ? "+" : ""}` +
        `${+(mv.accel_mps2 * mv.duration_s).toFixed(2)} m/s)` : "",
    ].filter(Boolean).join(", ") || "straight";
    const state = (mv, i) => i === at ? "in progress" : (t !== null && t > mv.end_s ? "done"
      : (t === null ? "to come" : `in ${(mv.t_s - t).toFixed(0)} s`));
    $("man").innerHTML = "<tr><th>#</th><th>from</th><th>to</th><th>what</th><th>now</th></tr>" +
      list.map((mv, i) => `<tr class="${i === at ? "active" : (t !== null && t > mv.end_s ? "done" : "")}">` +
        `<td>${i + 1}</td><td>${mv.t_s} s</td><td>${mv.end_s} s</td><td>${what(mv)}</td>` +
        `<td>${state(mv, i)}</td></tr>`).join("");
    W.drawn.manoeuvres = { ...(W.drawn.manoeuvres || {}), rows: list.length, t_s: t,
                           active: at >= 0 ? at : null };
  }

  // The IMM's model probabilities at the step shown (steps.csv's p_model_* columns).
  function updateImm(m) {
    const h = W.hello && W.hello.imm;
    if (!h || !m.imm) { W.drawn.imm = null; return; }
    const p = m.imm.p;
    h.models.forEach((mod, j) => {
      const row = $("imm").querySelector(`[data-model="${mod.name}"]`);
      if (!row) return;
      const v = p ? p[j] : null;
      row.querySelector("i").style.width = v === null ? "0%" : `${(100 * v).toFixed(1)}%`;
      row.querySelector(".val").textContent = v === null ? "-" : `${(100 * v).toFixed(1)}%`;
    });
    W.drawn.imm = { ...(W.drawn.imm || {}), k: m.imm.k, p, models: h.models.map((x) => x.name) };
  }

  // The scan counters: missed detections (empty scans) against lost packets, per receiver.
  function updateScans(m) {
    const d = W.hello && W.hello.detection, sc = m.scans;
    const t = sc ? sc.total : null;
    // Where it applies: detection as it is, or a scan other than one whole detection seen.
    const odd = t && (t.empty || t.incomplete || t.absent || t.inconsistent || t.detections !== t.scans);
    const show = !!t && (!!(d && !d.perfect) || !!odd);
    $("scan-panel").hidden = !show;
    if (!show) { W.drawn.scans = null; return; }
    const cols = sc.receivers;  // columns over the receivers: one row each
    const rx = cols.sysid.map((_, i) => Object.fromEntries(Object.keys(cols).map((k) => [k, cols[k][i]])));
    const per = (r) => (r.scans ? (r.detections / r.scans).toFixed(2) : "-");
    const row = (cls, id, r) => `<tr class="${cls}" data-rx="${id}"><td>${id}</td><td>${r.scans}</td>` +
      `<td>${r.empty}</td><td>${r.detections}</td><td>${per(r)}</td><td>${r.lost_parts}</td>` +
      `<td>${r.absent}</td></tr>`;
    $("scans").innerHTML = "<tr><th>rx</th><th>scans</th>" +
      '<th title="empty scans: nothing detected (missed detections)">empty</th>' +
      '<th title="detections held, false alarms among them">detections</th><th>per scan</th>' +
      '<th title="parts of scans lost on the link">lost</th>' +
      '<th title="scans of which nothing arrived">absent</th></tr>' +
      rx.map((r) => row("", r.sysid, r)).join("") + row("total", "all", t);
    $("scan-sum").textContent = `missed detections: ${t.empty} empty scans; lost packets: ` +
      `${t.lost_parts} parts of ${t.incomplete} scans, ${t.absent} scans absent` +
      (t.inconsistent ? `; ${t.inconsistent} inconsistent parts dropped` : "");
    W.drawn.scans = { receivers: rx.length, total: t };
  }

  // ------------------------------------------------------------------ interaction
  let drag = null;
  map.addEventListener("mousedown", (ev) => { drag = { x: ev.clientX, y: ev.clientY }; $("follow").checked = false; view.auto = false; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", (ev) => {
    if (!drag) return;
    view.e -= (ev.clientX - drag.x) / view.s; view.n += (ev.clientY - drag.y) / view.s;
    drag = { x: ev.clientX, y: ev.clientY }; dirty = true;
  });
  map.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    view.auto = false;
    const r = map.getBoundingClientRect();
    const mx = ev.clientX - r.left, my = ev.clientY - r.top;
    const e = view.e + (mx - map.width / 2) / view.s, n = view.n - (my - map.height / 2) / view.s;
    view.s *= Math.exp(-ev.deltaY * 0.0015);
    view.e = e - (mx - map.width / 2) / view.s; view.n = n + (my - map.height / 2) / view.s;
    dirty = true;
  }, { passive: false });
  $("fit").addEventListener("click", () => { view.auto = true; $("follow").checked = false; fit(); });
  $("follow").addEventListener("change", () => { dirty = true; });
  $("uav").addEventListener("change", () => { sendSelect(); dirty = true; });
  $("closeup").addEventListener("change", () => { dirty = true; });
  window.addEventListener("resize", () => { dirty = true; });

  // ------------------------------------------------------------------ frame loop
  function frame(now) {
    if (lastFrame !== null && W.connected && !W.ended) push(W.stats.frame_interval_ms, now - lastFrame, 600);
    lastFrame = now;
    let resized = false;
    for (const c of [map, $("crit"), $("cost"), $("immplot")]) {
      if (c.offsetParent !== null) resized = sizeCanvas(c) || resized;  // a hidden panel's: not sized
    }
    if (dirty || resized) {
      const t0 = performance.now();
      if (view.auto && !$("follow").checked && W.trails.size) fit();
      drawMap(); drawCriterion(); drawCost(); drawImm();
      W.drawn.k = W.state && W.state.estimate ? W.state.estimate.k : -1;
      W.drawn.steps = W.steps.length;
      push(W.stats.draw_ms, performance.now() - t0, 600);
      if (pendingSent !== null) {
        push(W.stats.latency_ms, performance.timeOrigin + performance.now() - pendingSent, 600);
        pendingSent = null;
      }
      dirty = false;
    }
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
  connect();
})();
