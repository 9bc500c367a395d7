// The robot's screen. One WebSocket: JSON state/hands messages and binary JPEG frames
// ([4-byte header length][JSON header][JPEG]); every frame drawn is acknowledged.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const view = $("view"), overlay = $("overlay");
  const vctx = view.getContext("2d", { willReadFrequently: location.search.includes("bench") });
  const octx = overlay.getContext("2d");
  const STEPS = ["name", "P0", "P1", "P2", "P3", "Aux1", "Aux2", "check", "scan", "views"];
  const POINTS = ["P0", "P1", "P2", "P3", "Aux1", "Aux2"];
  const BONES = [[0,1],[1,2],[2,3],[3,4],[0,5],[5,6],[6,7],[7,8],[5,9],[9,10],[10,11],[11,12],[9,13],[13,14],
                 [14,15],[15,16],[13,17],[17,18],[18,19],[19,20],[0,17]];
  const WHAT = { point: "hold to confirm", cancel: "hold to cancel", scan: "hold to start scan" };
  const bench = new URLSearchParams(location.search).has("bench");
  // what tests and the benchmark read back
  const stats = window.screenStats = { frames: 0, fps: 0, kind: null, latencies: [], state: null, connected: false };

  let model = null, hands = null, frameKind = null, pending = null, drawing = false, ws = null;
  let fpsCount = 0, fpsSince = performance.now();
  let prev = { state: null, points: 0 }, markTimer = null;

  // --- progress strip ---------------------------------------------------------------------------
  const strip = $("progress");
  for (const s of STEPS) {
    const li = document.createElement("li");
    li.dataset.step = s;
    li.textContent = s === "check" ? "check" : s === "views" ? "0 views" : s;
    strip.appendChild(li);
  }
  function stepOf(state) {
    if (state === "idle" || state === "name") return 0;
    if (POINTS.includes(state)) return 1 + POINTS.indexOf(state);
    if (state === "validate" || state === "rejected") return 7;
    if (state === "ready" || state === "scan" || state === "save") return 8;
    if (state === "done") return 10;
    return -1;
  }
  function drawStrip(st) {
    const state = st.state, names = st.point_names || [];
    const now = state === "paused" ? -1 : stepOf(state);
    strip.querySelectorAll("li").forEach((li, i) => {
      const s = li.dataset.step;
      let done = i < now || (POINTS.includes(s) && names.includes(s));
      if (s === "name" && st.object) done = true;
      if (s === "check" && (state === "ready" || state === "scan" || state === "save" || state === "done")) done = true;
      if (s === "views") { li.textContent = `${st.views_saved || 0} views`; done = (st.views_saved || 0) > 0; }
      li.className = (i === now && state !== "idle") ? (state === "rejected" ? "now failed" : "now") : done ? "done" : "";
    });
  }

  // --- marks (a point accepted, the 3° check) ---------------------------------------------------
  function mark(text, ok, ms) {
    const m = $("mark");
    m.textContent = text; m.className = ok ? "ok" : "bad"; m.hidden = false;
    clearTimeout(markTimer);
    if (ms) markTimer = setTimeout(() => { m.hidden = true; }, ms);
  }
  const deg = (x) => (typeof x === "number" && isFinite(x)) ? `${x.toFixed(1)}°` : "?";
  function marks(st) {
    const n = (st.point_names || []).length;
    if (n > prev.points && prev.state !== null) {
      const added = (st.point_names || []).filter((p) => !(prev.names || []).includes(p));
      mark(`✓ ${added.join(", ") || "point"} registered`, true, 2500);
    }
    if (st.state !== prev.state) {
      const c = st.check;
      if (st.state === "rejected") {
        mark(c ? `✗ Check failed: P1→P2 ${deg(c.angle_p1p2_deg)}, Aux1→Aux2 ${deg(c.angle_aux_deg)} (more than ${c.tolerance_deg}° apart)`
               : `✗ Check failed${st.last_error ? ": " + st.last_error : ""}`, false, 0);
      } else if (st.state === "ready" && c && c.accepted) {
        mark(`✓ Box fits: P1→P2 ${deg(c.angle_p1p2_deg)}, Aux1→Aux2 ${deg(c.angle_aux_deg)}`, true, 4000);
      } else if (prev.state === "rejected") {
        $("mark").hidden = true;
      }
    }
    prev = { state: st.state, points: n, names: st.point_names || [] };
  }

  // --- state --------------------------------------------------------------------------------------
  function onState(m) {
    model = m;
    const st = m.status || {};
    stats.state = st.state;
    $("prompt").textContent = m.prompt || "";
    $("state").textContent = st.state || "–";
    drawStrip(st);
    marks(st);
    const heard = $("heard");
    if (m.heard && ["idle", "name"].includes(st.state)) {
      heard.textContent = m.heard.is_final ? `“${m.heard.text}”` : `${m.heard.text} …`;
      heard.className = m.heard.is_final ? "heard" : "heard partial";
    } else if (!["idle", "name"].includes(st.state)) {
      heard.textContent = "";
    }
    $("lname").textContent = st.object || "–";
    $("lowner").textContent = st.owner || "–";
    $("lplace").textContent = st.place || "–";
    const ul = $("health");
    ul.textContent = "";
    for (const [kind, s] of Object.entries(m.health || {})) {
      const li = document.createElement("li");
      li.className = s; li.dataset.kind = kind; li.textContent = kind;
      const span = document.createElement("span"); span.textContent = s; li.appendChild(span);
      ul.appendChild(li);
    }
    $("error").textContent = st.last_error ? `Last error: ${st.last_error}` : "";
    const cd = m.countdown, ring = $("ring");
    if (cd && cd.total_s > 0 && cd.remaining_s > 0) {
      const p = typeof cd.progress === "number" ? cd.progress : 1 - cd.remaining_s / cd.total_s;
      $("ringarc").style.strokeDashoffset = String(314.16 * (1 - Math.max(0, Math.min(1, p))));
      $("ringsec").textContent = Math.max(0, cd.remaining_s).toFixed(1);
      $("ringwhat").textContent = WHAT[cd.what] || cd.what;
      ring.hidden = false; ring.dataset.what = cd.what; stats.rings = (stats.rings || 0) + 1;
    } else {
      ring.hidden = true;
    }
    $("b-scan").disabled = st.state !== "ready";
    $("viewlabel").textContent = m.view === "preview" ? `last saved view (${st.views_saved || 0})` : "camera";
    drawOverlay();
  }

  // --- overlay: hands, fingertip + samples, points, box --------------------------------------------
  function drawOverlay() {
    const W = overlay.width, H = overlay.height;
    octx.clearRect(0, 0, W, H);
    if (!model || frameKind !== "camera") return;
    const ov = model.overlay || {};
    stats.box = (ov.box_edges || []).length; stats.points = (ov.points || []).length;
    const lw = Math.max(2, W / 400);
    if (ov.box_edges && ov.box_edges.length) {
      octx.strokeStyle = "#ffd400"; octx.lineWidth = lw * 1.6;
      for (const e of ov.box_edges) {
        octx.beginPath();
        e.forEach(([u, v], i) => (i ? octx.lineTo(u * W, v * H) : octx.moveTo(u * W, v * H)));
        octx.stroke();
      }
    }
    if (window.drawProposal) window.drawProposal(octx, ov, W, H, lw);   // a box proposed after a touch
    if (ov.box_2d) {
      const [x0, y0, x1, y1] = ov.box_2d;
      octx.setLineDash([lw * 4, lw * 3]); octx.strokeStyle = "#4db8ff"; octx.lineWidth = lw;
      octx.strokeRect(x0 * W, y0 * H, (x1 - x0) * W, (y1 - y0) * H); octx.setLineDash([]);
    }
    octx.font = `bold ${Math.round(H / 26)}px sans-serif`;
    for (const p of ov.points || []) {
      const x = p.uv[0] * W, y = p.uv[1] * H;
      octx.fillStyle = "#ff2bd6"; octx.strokeStyle = "#000"; octx.lineWidth = lw;
      octx.beginPath(); octx.arc(x, y, lw * 4, 0, 2 * Math.PI); octx.fill(); octx.stroke();
      octx.fillStyle = "#fff"; octx.strokeText(p.name, x + lw * 5, y - lw * 4); octx.fillText(p.name, x + lw * 5, y - lw * 4);
    }
    if (hands) {
      for (const h of hands.hands || []) {
        octx.strokeStyle = h.side === "right" ? "#2ee66b" : "#4db8ff"; octx.lineWidth = lw;
        for (const [a, b] of BONES) {
          octx.beginPath(); octx.moveTo(h.pts[a][0] * W, h.pts[a][1] * H); octx.lineTo(h.pts[b][0] * W, h.pts[b][1] * H); octx.stroke();
        }
        octx.fillStyle = octx.strokeStyle;
        for (const [u, v] of h.pts) { octx.beginPath(); octx.arc(u * W, v * H, lw * 1.5, 0, 2 * Math.PI); octx.fill(); }
        if (h.side === "right") {
          const [u, v] = h.pts[8];
          octx.strokeStyle = "#fff"; octx.lineWidth = lw * 1.5;
          octx.beginPath(); octx.arc(u * W, v * H, lw * 7, 0, 2 * Math.PI); octx.stroke();
          const cd = model.countdown;
          if (cd && cd.what === "point" && typeof cd.samples === "number") {
            const t = `${cd.samples} samples`;
            octx.fillStyle = "#fff"; octx.strokeStyle = "#000"; octx.lineWidth = lw * 1.5;
            octx.strokeText(t, u * W + lw * 9, v * H + lw * 4); octx.fillText(t, u * W + lw * 9, v * H + lw * 4);
          }
        }
      }
    }
  }

  // --- frames ---------------------------------------------------------------------------------------
  async function onFrame(buf) {
    const n = new DataView(buf).getUint32(0);
    const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
    const bmp = await createImageBitmap(new Blob([new Uint8Array(buf, 4 + n)], { type: "image/jpeg" }));
    if (pending) { pending.bmp.close(); ack(); }
    pending = { head, bmp };
    if (!drawing) { drawing = true; requestAnimationFrame(draw); }
  }
  function readStamp() {
    // the benchmark writes 32 bits of the send time (ms) as blocks of 1/40 image width along the top
    const W = view.width, H = view.height, y = Math.floor(H / 48);
    const row = vctx.getImageData(0, y, W, 1).data;
    let v = 0;
    for (let i = 0; i < 32; i++) {
      const x = Math.floor((i + 0.5) * W / 40);
      v = (v * 2) + (row[4 * x + 1] > 127 ? 1 : 0);
    }
    return v;
  }
  function draw() {
    drawing = false;
    const f = pending; pending = null;
    if (!f) return;
    if (view.width !== f.bmp.width || view.height !== f.bmp.height) {
      view.width = overlay.width = f.bmp.width; view.height = overlay.height = f.bmp.height;
    }
    vctx.drawImage(f.bmp, 0, 0);
    f.bmp.close();
    if (bench && f.head.kind === "camera") {
      const sent = readStamp(), now = Date.now() % 4294967296;
      stats.latencies.push((now - sent + 4294967296) % 4294967296);
    }
    if (frameKind !== f.head.kind) { frameKind = f.head.kind; }
    stats.kind = frameKind; stats.frames++; stats.lastSeq = f.head.seq;
    fpsCount++;
    const t = performance.now();
    if (t - fpsSince >= 1000) { stats.fps = fpsCount * 1000 / (t - fpsSince); fpsCount = 0; fpsSince = t; }
    drawOverlay();
    ack();
  }
  function ack() { if (ws && ws.readyState === 1) ws.send('{"type":"ack"}'); }

  // --- connection -------------------------------------------------------------------------------------
  function connect() {
    ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { stats.connected = true; };
    ws.onmessage = (e) => {
      if (typeof e.data !== "string") { onFrame(e.data); return; }
      const m = JSON.parse(e.data);
      if (m.type === "state") onState(m);
      else if (m.type === "hands") { hands = m; drawOverlay(); }
    };
    ws.onclose = () => {
      stats.connected = false;
      $("prompt").textContent = "The screen lost the robot. Reconnecting…";
      setTimeout(connect, 1000);
    };
  }

  // --- buttons -----------------------------------------------------------------------------------------
  async function control(op, text) {
    const toast = $("toast");
    toast.textContent = "…";
    try {
      const r = await fetch("/api/control", { method: "POST", headers: { "Content-Type": "application/json" },
                                               body: JSON.stringify(text === undefined ? { op } : { op, text }) });
      const body = await r.json();
      toast.textContent = body.ok ? `${op}: sent` : `${op} failed: ${body.error}`;
    } catch (err) {
      toast.textContent = `${op} failed: ${err}`;
    }
  }
  document.querySelectorAll("button[data-op]").forEach((b) => b.addEventListener("click", () => control(b.dataset.op)));
  const dlg = $("labeldialog");
  $("b-label").addEventListener("click", () => { $("labeltext").value = ""; dlg.showModal(); $("labeltext").focus(); });
  $("labelform").addEventListener("submit", (e) => {
    const text = $("labeltext").value.trim();
    if (e.submitter && e.submitter.value === "send" && text) control("label", text);
  });
  connect();
})();
