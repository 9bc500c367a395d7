// The robot's screen. One WebSocket: JSON state/hands messages and binary JPEG frames
// ([4-byte header length][JSON header][JPEG]); every frame drawn is acknowledged.
// What each dialog state shows comes from the server (model.ui: progress, guide card, buttons,
// the pictogram's geometry); this page only draws it. A guide card kind is one entry of GUIDES.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const SVG = "http://www.w3.org/2000/svg";
  const view = $("view"), overlay = $("overlay");
  const vctx = view.getContext("2d", { willReadFrequently: location.search.includes("bench") });
  const octx = overlay.getContext("2d");
  const BONES = [[0,1],[1,2],[2,3],[3,4],[0,5],[5,6],[6,7],[7,8],[5,9],[9,10],[10,11],[11,12],[9,13],[13,14],
                 [14,15],[15,16],[13,17],[17,18],[18,19],[19,20],[0,17]];
  const WHAT = { point: "confirm", cancel: "cancel", scan: "start scan" };
  const bench = new URLSearchParams(location.search).has("bench");
  // what tests and the benchmark read back
  const stats = window.screenStats = { frames: 0, fps: 0, kind: null, latencies: [], state: null, connected: false,
                                       labels: [], guide: null, notice: "" };

  let model = null, hands = null, frameKind = null, pending = null, drawing = false, ws = null;
  let fpsCount = 0, fpsSince = performance.now();
  let prev = { state: null, names: [] };
  let news = null;                                  // {text, cls, until (ms) | state (shown while in it)}
  let errorSeen = { text: null, state: null };      // an error shows while the state it came in lasts

  // --- text that fits its box ------------------------------------------------------------------
  function fits(el, span) {
    return span.scrollHeight <= el.clientHeight + 0.5 && span.scrollWidth <= el.clientWidth + 0.5;
  }
  function fit(el) {
    const span = el.firstElementChild;
    if (!span) return;
    const max = parseFloat(getComputedStyle(el).fontSize);
    span.style.fontSize = `${max}px`;
    if (fits(el, span)) return;
    let lo = Math.max(9, max * 0.3), hi = max;
    for (let i = 0; i < 9; i++) {
      const mid = (lo + hi) / 2;
      span.style.fontSize = `${mid}px`;
      if (fits(el, span)) lo = mid; else hi = mid;
    }
    span.style.fontSize = `${lo}px`;
  }
  function setText(id, text) {
    const el = $(id), span = el.firstElementChild;
    if (span.textContent !== text) { span.textContent = text; }
    fit(el);
  }
  const fitAll = () => document.querySelectorAll(".fit").forEach(fit);

  // --- progress strip ---------------------------------------------------------------------------
  function drawStrip(steps) {
    const strip = $("progress");
    if (strip.children.length !== steps.length) {
      strip.textContent = "";
      for (const s of steps) { const li = document.createElement("li"); li.dataset.step = s.step; strip.appendChild(li); }
    }
    steps.forEach((s, i) => {
      const li = strip.children[i];
      li.dataset.step = s.step; li.textContent = s.text; li.className = s.cls;
    });
    fitStrip();
  }
  function fitStrip() {
    // one size for every step: the largest at which each step's text fits its cell
    const strip = $("progress"), items = [...strip.children];
    strip.style.fontSize = "";
    items.forEach((li) => { li.style.fontSize = ""; });
    let size = parseFloat(getComputedStyle(items[0] || strip).fontSize);
    while (size > 8 && items.some((li) => li.scrollWidth > li.clientWidth + 0.5)) {
      size *= 0.93;
      items.forEach((li) => { li.style.fontSize = `${size}px`; });
    }
  }

  // --- the news line: a point registered, the 3° check, an error, a button's answer ----------------
  const deg = (x) => (typeof x === "number" && isFinite(x)) ? `${x.toFixed(1)}°` : "?";
  function checkText(c, ok) {
    if (!c) return ok ? "✓ Box fits" : "✗ Check failed";
    const angles = `P1→P2 ${deg(c.angle_p1p2_deg)}, Aux1→Aux2 ${deg(c.angle_aux_deg)}`;
    return ok ? `✓ Box fits: ${angles}` : `✗ Check failed: ${angles} (more than ${c.tolerance_deg}° apart)`;
  }
  function onTransition(st) {
    const names = st.point_names || [];
    const added = names.filter((p) => !prev.names.includes(p));
    if (added.length && prev.state !== null && st.state !== prev.state) {
      news = { text: `✓ ${added.join(", ")} registered`, cls: "ok", until: performance.now() + 2500 };
    }
    if (st.state !== prev.state) {
      if (st.state === "rejected") news = { text: checkText(st.check, false), cls: "bad", state: "rejected" };
      else if (st.state === "ready" && st.check && st.check.accepted) news = { text: checkText(st.check, true), cls: "ok", state: "ready" };
      else if (st.state === "done") news = { text: `✓ Saved: ${st.object || "the objects"}, ${plural(st.views_saved || 0, "view")}`, cls: "ok", state: "done" };
      else if (prev.state === "rejected" && st.check) news = { text: `Point again: ${checkText(st.check, false).slice(2)}`, cls: "bad", state: st.state };
    }
    if ((st.last_error || null) !== errorSeen.text) errorSeen = { text: st.last_error || null, state: st.state };
    prev = { state: st.state, names };
  }
  function drawNotice(st) {
    const now = performance.now();
    let n = null;
    if (errorSeen.text && errorSeen.state === st.state) n = { text: `Error: ${errorSeen.text}`, cls: "bad" };
    else if (news && (news.state ? news.state === st.state : now < news.until)) n = news;
    const el = $("notice");
    el.className = `fit ${n ? n.cls : "none"}`;
    setText("notice", n ? n.text : "");
    stats.notice = n ? n.text : "";
  }
  function toast(text, cls) { news = { text, cls, until: performance.now() + 4000 }; if (model) drawNotice(model.status || {}); }

  // --- the guide card: the pictogram or words, per kind --------------------------------------------
  function svg(tag, attrs, parent) {
    const el = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
    parent.appendChild(el);
    return el;
  }
  function drawBox(pic, cls, parent) {
    const c = pic.corners;
    const top = [4, 5, 6, 7].map((i) => c[i].join(",")).join(" ");
    const front = [0, 1, 5, 4].map((i) => c[i].join(",")).join(" ");
    svg("polygon", { points: top, class: "face" }, parent);
    svg("polygon", { points: front, class: "face" }, parent);
    for (const [a, b, hidden] of pic.edges) {
      svg("line", { x1: c[a][0], y1: c[a][1], x2: c[b][0], y2: c[b][1], class: `edge ${hidden ? "hidden" : ""} ${cls}` }, parent);
    }
  }
  function drawPoints(pic, ui, parent) {
    const done = (model.status || {}).point_names || [];
    for (const name of ui.point_names) {
      const [x, y] = pic.points[name], label = pic.labels[name];
      const cls = name === ui.next_point ? "next" : done.includes(name) ? "done" : "";
      svg("circle", { cx: x, cy: y, r: cls === "next" ? 0.05 : 0.032, class: `pt ${cls}` }, parent);
      const t = svg("text", { x: label.at[0], y: label.at[1], "text-anchor": label.anchor, class: cls, "data-point": name }, parent);
      t.textContent = name;
    }
  }
  const GUIDES = {
    points: (m) => ({ picto: "points", text: `${(m.status.point_names || []).length} of ${m.ui.point_names.length} points taken` }),
    check: (m) => ({ picto: "points", text: m.status.state === "rejected" ? checkText(m.status.check, false) : "Checking the box…" }),
    box: (m) => ({ picto: "points", text: checkText(m.status.check, true) }),
    proposal: (m) => ({ picto: "proposal", text: m.ui.proposal.question }),
    idle: (m) => (m.ui.saved ? { text: `Last saved: ${savedText(m.ui.saved)}` }
                             : { picto: "points", text: "After its name you point at these six points, one after the other." }),
    name: () => ({ text: "Say: start · name · space · owner · space · place · end" }),
    clash: () => ({ text: "Open right hand: keep both. Right fist: replace the old one. Then close the left hand." }),
    scan: (m) => ({ picto: m.scan_map ? "map" : undefined, text: scanText(m) }),
    saved: (m) => ({ text: m.ui.saved ? `Saved ${savedText(m.ui.saved)}.\nNext: ${m.ui.saved.next}` : "Done." }),
    paused: (m) => ({ text: `Waiting for: ${(m.status.stale_inputs || []).join(", ") || "an input"}` }),
    prompt: (m) => ({ text: m.prompt || "" }),
    connecting: () => ({ text: "Waiting for the robot's labelbot service. The buttons work once it answers." }),
  };
  function scanText(m) {
    // under the map: the views, the plan's note (why it ends short), the grid's warning (no map, or stale)
    const views = plural(m.status.views_saved || 0, "view"), more = [];
    if (m.scan_map && m.scan_map.note) more.push(m.scan_map.note);
    const fg = m.status.floor_grid;
    if (fg && ["missing", "stale"].includes(fg.map) && fg.text) more.push(fg.text);
    // with words under it, the first line is short: they must fit the card too
    return [more.length ? `Scanning: ${views} saved. Keep clear.` : `Scanning: ${views} saved. Please keep clear of the robot.`,
            ...more].join("\n");
  }
  const plural = (n, word) => `${n} ${word}${n === 1 ? "" : "s"}`;
  function savedText(s) {
    return `${s.object || "the objects"}: ${plural(s.views, "view")}\nin ${s.where}`;
  }
  // --- the scan's map: grid, footprints, sides by coverage, stops by state, the path ahead (north up) ------
  function shareColour(share, target) {
    const t = Math.max(0, Math.min(1, share / (target || 0.9)));     // red (unseen) .. green (covered)
    return `hsl(${Math.round(120 * t)}, 85%, ${t >= 1 ? 50 : 55}%)`;
  }
  function drawMap(pic, map) {
    const [x0, y0, x1, y1] = map.bounds, W = x1 - x0, H = y1 - y0, S = Math.max(W, H);
    const X = (x) => (x - x0).toFixed(3), Y = (y) => (y1 - y).toFixed(3);
    pic.setAttribute("viewBox", `0 0 ${W.toFixed(3)} ${H.toFixed(3)}`);
    if (map.grid) svg("image", { href: map.grid, x: 0, y: 0, width: W.toFixed(3), height: H.toFixed(3),
                                 preserveAspectRatio: "none", class: "grid" }, pic);
    svg("rect", { x: 0, y: 0, width: W.toFixed(3), height: H.toFixed(3), class: "frame" }, pic);
    for (const t of map.targets) {
      svg("polygon", { points: t.corners.map(([x, y]) => `${X(x)},${Y(y)}`).join(" "), class: "footprint",
                       "data-target": t.id }, pic);
      for (const sd of t.sides) {
        svg("line", { x1: X(sd.a[0]), y1: Y(sd.a[1]), x2: X(sd.b[0]), y2: Y(sd.b[1]), class: "side",
                      "data-face": sd.face, "data-share": sd.share,
                      style: `stroke: ${shareColour(sd.share, map.coverage_target)}` }, pic);
      }
    }
    if (map.path.length > 1) {
      svg("polyline", { points: map.path.map(([x, y]) => `${X(x)},${Y(y)}`).join(" "), class: "path" }, pic);
    }
    const L = 0.045 * S;
    for (const st of map.stops) {
      const c = Math.cos(st.yaw), s = Math.sin(st.yaw);
      const tip = [st.x + L * c, st.y + L * s], l = [st.x - 0.6 * L * c - 0.55 * L * s, st.y - 0.6 * L * s + 0.55 * L * c],
            r = [st.x - 0.6 * L * c + 0.55 * L * s, st.y - 0.6 * L * s - 0.55 * L * c];
      svg("polygon", { points: [tip, l, r].map(([x, y]) => `${X(x)},${Y(y)}`).join(" "), class: `stop ${st.state}`,
                       "data-stop": st.stop }, pic);
    }
    const fs = 0.055 * S;
    for (const t of map.targets) {
      // beside the footprint: above it, or below where it is near the top; kept inside the map
      const xs = t.corners.map((c) => c[0]), ys = t.corners.map((c) => c[1]);
      const cx = Math.min(Math.max((Math.min(...xs) + Math.max(...xs)) / 2 - x0, 0.3 * W), 0.7 * W);
      const top = y1 - Math.max(...ys), below = y1 - Math.min(...ys);
      const ty = top > 1.6 * fs ? top - 0.5 * fs : Math.min(below + 1.1 * fs, H - 0.2 * fs);
      const el = svg("text", { x: cx.toFixed(3), y: ty.toFixed(3), "text-anchor": "middle", class: "sides",
                               style: `font-size: ${fs.toFixed(3)}px` }, pic);
      el.textContent = t.text;
    }
    stats.map = { stops: map.stops.length, targets: map.targets.length, grid: !!map.grid };
  }
  function drawGuide(m) {
    const kind = !m.connected ? "connecting" : GUIDES[m.ui.guide] ? m.ui.guide : "prompt";
    const g = GUIDES[kind](m), pic = $("picto");
    stats.guide = kind;
    pic.textContent = "";
    pic.hidden = !g.picto;
    const drawing = g.picto === "proposal" ? m.ui.proposal.pictogram : m.ui.pictogram;
    pic.setAttribute("viewBox", `0 0 ${drawing.width} 1`);
    $("guidecard").classList.toggle("textonly", !g.picto);
    pic.classList.toggle("map", g.picto === "map");
    $("guidecard").classList.toggle("withmap", g.picto === "map");
    if (g.picto === "map") drawMap(pic, m.scan_map); else stats.map = null;
    if (g.picto === "points") { drawBox(m.ui.pictogram, "", pic); drawPoints(m.ui.pictogram, m.ui, pic); }
    if (g.picto === "proposal") {
      drawBox(m.ui.proposal.pictogram, "proposal", pic);
      if (stats.boxColour) pic.style.setProperty("--proposal", css(stats.boxColour));   // as in the image
    }
    setText("guidetext", g.text);
  }

  // --- state ----------------------------------------------------------------------------------------
  function drawButtons(m) {
    const enabled = m.ui.buttons, on = stats.connected && m.connected;
    document.querySelectorAll("#buttons button").forEach((b) => {
      b.disabled = !(on && enabled[b.dataset.op]);
      let note = on ? "" : "connecting…";
      if (on && b.dataset.op === "scan" && enabled.scan && m.status.state === "idle") note = "known objects";
      b.querySelector("small").textContent = note;
    });
    document.body.classList.toggle("connecting", !on);
  }
  function drawLabel(m) {
    const st = m.status, heard = $("heard");
    if (m.heard && ["idle", "name"].includes(st.state)) {
      heard.textContent = m.heard.is_final ? `“${m.heard.text}”` : `${m.heard.text} …`;
      heard.className = m.heard.is_final ? "heard" : "heard partial";
    } else {
      heard.textContent = "";
    }
    $("lname").textContent = st.object || "–";
    $("lowner").textContent = st.owner || "–";
    $("lplace").textContent = st.place || "–";
  }
  function drawHealth(health) {
    const ul = $("health");
    ul.textContent = "";
    for (const [kind, s] of Object.entries(health || {})) {
      const li = document.createElement("li");
      li.className = s; li.dataset.kind = kind; li.title = `${kind}: ${s}`;
      li.textContent = s === "alive" ? kind : `${kind}: ${s}`;
      ul.appendChild(li);
    }
  }
  function drawRing(cd) {
    const ring = $("ring");
    if (cd && cd.total_s > 0 && cd.remaining_s > 0) {
      const p = typeof cd.progress === "number" ? cd.progress : 1 - cd.remaining_s / cd.total_s;
      $("ringarc").style.strokeDashoffset = String(314.16 * (1 - Math.max(0, Math.min(1, p))));
      $("ringsec").textContent = Math.max(0, cd.remaining_s).toFixed(1);
      $("ringwhat").textContent = WHAT[cd.what] || cd.what;
      $("ringsamples").textContent = cd.what === "point" && typeof cd.samples === "number" ? `${cd.samples} samples` : "";
      ring.hidden = false; ring.dataset.what = cd.what; stats.rings = (stats.rings || 0) + 1;
    } else {
      ring.hidden = true;
    }
  }
  function onState(m) {
    model = m;
    const st = m.status || {};
    stats.state = st.state;
    if (!m.connected) {
      setText("prompt", "Connecting to the robot…");
    } else {
      setText("prompt", m.prompt || "");
    }
    setText("state", st.state || "–");
    $("viewlabel").textContent = m.view === "preview" ? `last saved view (${st.views_saved || 0})` : "live camera";
    drawStrip(m.ui.steps);
    onTransition(st);
    drawNotice(st);
    drawGuide(m);
    drawLabel(m);
    drawHealth(m.health);
    drawRing(m.countdown);
    drawButtons(m);
    drawOverlay();
  }

  // --- overlay: hands, fingertip, points (names placed apart), boxes ------------------------------------
  const overlapArea = (a, b) => Math.max(0, Math.min(a[2], b[2]) - Math.max(a[0], b[0])) *
                                Math.max(0, Math.min(a[3], b[3]) - Math.max(a[1], b[1]));
  function placeLabels(items, W, H, r, fontPx) {
    // each name goes where it covers no name placed before and no other point, nearest first; where
    // every place is taken, where it covers least (a name over a name weighs ten times a point)
    const dots = items.map((p) => [p.x - r, p.y - r, p.x + r, p.y + r]);
    const placed = [];
    for (const [i, p] of items.entries()) {
      const w = octx.measureText(p.name).width + fontPx * 0.5, h = fontPx * 1.3;
      let best = null, bestCost = Infinity;
      for (const k of [1, 2, 3, 4.5]) {
        const g = r * 1.3 * k;
        const offsets = [[g, -g - h], [-g - w, -g - h], [g, g], [-g - w, g], [-w / 2, -g * 1.5 - h], [-w / 2, g * 1.5],
                         [g * 1.5, -h / 2], [-g * 1.5 - w, -h / 2]];
        for (const [dx, dy] of offsets) {
          const x = Math.min(Math.max(p.x + dx, 0), W - w), y = Math.min(Math.max(p.y + dy, 0), H - h);
          const rect = [x, y, x + w, y + h];
          const cost = 10 * placed.reduce((s, q) => s + overlapArea(rect, q), 0) +
                       dots.reduce((s, d, j) => s + (j === i ? 0 : overlapArea(rect, d)), 0) + k;
          if (cost < bestCost) { best = rect; bestCost = cost; }
        }
        if (bestCost < 5) break;
      }
      placed.push(best);
    }
    return placed;
  }
  function pageRects(rects, W, H) {
    const b = overlay.getBoundingClientRect(), s = Math.min(b.width / W, b.height / H);
    const ox = b.left + (b.width - W * s) / 2, oy = b.top + (b.height - H * s) / 2;
    return rects.map(([x0, y0, x1, y1]) => [ox + x0 * s, oy + y0 * s, ox + x1 * s, oy + y1 * s]);
  }
  function strokeEdges(edges, color, width, W, H) {
    // solid edges on a dark halo, readable on any background
    for (const [style, w] of [["rgba(0,0,0,0.85)", width + 2 * Math.max(1, width / 3)], [color, width]]) {
      octx.strokeStyle = style; octx.lineWidth = w; octx.lineJoin = "round";
      for (const e of edges) {
        octx.beginPath();
        e.forEach(([u, v], i) => (i ? octx.lineTo(u * W, v * H) : octx.moveTo(u * W, v * H)));
        octx.stroke();
      }
    }
  }
  // the box colour: of the palette (service/dataset/preview.py, as the saved previews), the one that
  // differs most (CIELAB) from the image under the box; chosen again when the box or the view changes
  const boxColour = { key: null, rgb: null };
  function lab([r, g, b]) {
    const lin = (c) => { c /= 255; return c <= 0.04045 ? c / 12.92 : ((c + 0.055) / 1.055) ** 2.4; };
    const [R, G, B] = [lin(r), lin(g), lin(b)];
    const f = (t) => (t > 0.008856 ? Math.cbrt(t) : 7.787 * t + 16 / 116);
    const x = f((0.4124 * R + 0.3576 * G + 0.1805 * B) / 0.95047), y = f(0.2126 * R + 0.7152 * G + 0.0722 * B),
          z = f((0.0193 * R + 0.1192 * G + 0.9505 * B) / 1.08883);
    return [116 * y - 16, 500 * (x - y), 200 * (y - z)];
  }
  function contrastColour(edges, W, H) {
    const palette = (model.ui && model.ui.palette) || [[255, 214, 0]];
    const pts = edges.flat();
    if (!pts.length) return palette[0];
    const key = `${frameKind}:${view.width}:${JSON.stringify(pts[0])}:${pts.length}:${Math.floor(performance.now() / 1000)}`;
    if (boxColour.key === key) return boxColour.rgb;
    const us = pts.map((p) => p[0] * W), vs = pts.map((p) => p[1] * H);
    const x0 = Math.max(0, Math.floor(Math.min(...us))), y0 = Math.max(0, Math.floor(Math.min(...vs)));
    const x1 = Math.min(W, Math.ceil(Math.max(...us))), y1 = Math.min(H, Math.ceil(Math.max(...vs)));
    if (x1 - x0 < 2 || y1 - y0 < 2) return palette[0];
    const data = vctx.getImageData(x0, y0, x1 - x0, y1 - y0).data, step = Math.max(1, Math.floor(data.length / 4 / 2500));
    const px = [];
    for (let i = 0; i < data.length / 4; i += step) px.push(lab([data[4 * i], data[4 * i + 1], data[4 * i + 2]]));
    let best = palette[0], bestScore = -1;
    for (const c of palette) {
      const L = lab(c), d = px.map((q) => Math.hypot(q[0] - L[0], q[1] - L[1], q[2] - L[2])).sort((a, b) => a - b);
      const score = d[Math.floor(d.length * 0.1)];
      if (score > bestScore) { best = c; bestScore = score; }
    }
    Object.assign(boxColour, { key, rgb: best });
    return best;
  }
  const css = ([r, g, b]) => `rgb(${r},${g},${b})`;
  function drawPointsOverlay(points, W, H, lw) {
    const fontPx = Math.round(H / 24), r = lw * 4;
    octx.font = `bold ${fontPx}px sans-serif`; octx.textBaseline = "top";
    const items = points.map((p) => ({ name: p.name, x: p.uv[0] * W, y: p.uv[1] * H }));
    const rects = placeLabels(items, W, H, r, fontPx);
    items.forEach((p, i) => {
      octx.fillStyle = "#fff"; octx.strokeStyle = "#000"; octx.lineWidth = lw * 1.5;
      octx.beginPath(); octx.arc(p.x, p.y, r, 0, 2 * Math.PI); octx.fill(); octx.stroke();
      const [x0, y0, x1, y1] = rects[i];
      const nx = Math.min(Math.max(p.x, x0), x1), ny = Math.min(Math.max(p.y, y0), y1);
      if (Math.hypot(nx - p.x, ny - p.y) > r * 2.5) {          // a name placed away from its point: a leader
        octx.strokeStyle = "#fff"; octx.lineWidth = Math.max(1, lw / 2);
        octx.beginPath(); octx.moveTo(p.x, p.y); octx.lineTo(nx, ny); octx.stroke();
      }
      octx.fillStyle = "rgba(0,0,0,0.72)"; octx.fillRect(x0, y0, x1 - x0, y1 - y0);
      octx.fillStyle = "#fff"; octx.fillText(p.name, x0 + fontPx * 0.25, y0 + fontPx * 0.15);
    });
    stats.labels = pageRects(rects, W, H).map((rect, i) => ({ name: items[i].name, rect }));
  }
  function drawHands(W, H, lw) {
    for (const h of (hands && hands.hands) || []) {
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
      }
    }
  }
  function drawOverlay() {
    const W = overlay.width, H = overlay.height;
    octx.clearRect(0, 0, W, H);
    stats.labels = [];
    if (!model || frameKind !== "camera") return;
    const ov = model.overlay || {};
    stats.box = (ov.box_edges || []).length; stats.points = (ov.points || []).length;
    stats.proposal = (ov.proposal_edges || []).length;
    const lw = Math.max(2, W / 400);
    const boxEdges = (ov.box_edges || []).length ? ov.box_edges : ov.proposal_edges || [];
    const colour = boxEdges.length ? contrastColour(boxEdges, W, H) : null;
    stats.boxColour = colour;
    if (window.drawProposal) window.drawProposal(octx, ov, W, H, lw);   // a proposed object's mask (proposal.js)
    strokeEdges(ov.box_edges || [], colour && css(colour), lw * 1.6, W, H);
    strokeEdges(ov.proposal_edges || [], colour && css(colour), lw * 2.2, W, H);
    if (ov.box_2d) {
      const [x0, y0, x1, y1] = ov.box_2d;
      octx.setLineDash([lw * 4, lw * 3]); octx.strokeStyle = "#4db8ff"; octx.lineWidth = lw;
      octx.strokeRect(x0 * W, y0 * H, (x1 - x0) * W, (y1 - y0) * H); octx.setLineDash([]);
    }
    drawHands(W, H, lw);
    drawPointsOverlay(ov.points || [], W, H, lw);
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
      document.documentElement.style.setProperty("--ar", `${f.bmp.width} / ${f.bmp.height}`);
    }
    vctx.drawImage(f.bmp, 0, 0);
    f.bmp.close();
    if (bench && f.head.kind === "camera") {
      const sent = readStamp(), now = Date.now() % 4294967296;
      stats.latencies.push((now - sent + 4294967296) % 4294967296);
    }
    frameKind = f.head.kind;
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
      setText("prompt", "The screen lost the robot. Reconnecting…");
      if (model) drawButtons(model);
      setTimeout(connect, 1000);
    };
  }

  // --- buttons -----------------------------------------------------------------------------------------
  async function control(op, text) {
    toast(`${op}: sending…`, "info");
    try {
      const r = await fetch("/api/control", { method: "POST", headers: { "Content-Type": "application/json" },
                                               body: JSON.stringify(text === undefined ? { op } : { op, text }) });
      const body = await r.json();
      toast(body.ok ? `${op}: ${(body.result && body.result.message) || "sent"}` : `${op} failed: ${body.error}`,
            body.ok ? "info" : "bad");
    } catch (err) {
      toast(`${op} failed: ${err}`, "bad");
    }
  }
  document.querySelectorAll("button[data-op]").forEach((b) => {
    if (b.dataset.op !== "label") b.addEventListener("click", () => control(b.dataset.op));
  });
  const dlg = $("labeldialog");
  $("b-label").addEventListener("click", () => { $("labeltext").value = ""; dlg.showModal(); $("labeltext").focus(); });
  $("labelform").addEventListener("submit", (e) => {
    const text = $("labeltext").value.trim();
    if (e.submitter && e.submitter.value === "send" && text) control("label", text);
  });
  window.addEventListener("resize", () => { fitAll(); fitStrip(); drawOverlay(); });
  fitAll();
  connect();
})();
