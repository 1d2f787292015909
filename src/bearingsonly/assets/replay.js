/* Replay panel of report.html: plain JavaScript on two <canvas> elements.
 *
 * Reads the JSON of <script id="bo-replay-data"> (layout: bearingsonly.replay), inflates
 * its channels with the browser's DecompressionStream, and draws one run of one case at
 * one step. World coordinates are km, x east and y north; bearings are clockwise from
 * north, courses and ellipse angles counter-clockwise from east. The drawn state is
 * mirrored in data-* attributes of the panel (for tests and for anyone scripting it).
 */
(function () {
  "use strict";

  var root = document.getElementById("bo-replay");
  var source = document.getElementById("bo-replay-data");
  if (!root || !source) { return; }
  var status = root.querySelector("[data-role=status]");

  function fail(message, error) {
    root.dataset.ready = "error";
    status.textContent = "Replay unavailable: " + message;
    status.classList.add("bo-error");
    console.error("bearingsonly replay: " + message, error || "");
  }

  // ------------------------------------------------------------------ decoding

  function bytesOf(b64) {
    var s = atob(b64);
    var out = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) { out[i] = s.charCodeAt(i); }
    return out;
  }

  function inflate(b64) {
    var stream = new Blob([bytesOf(b64)]).stream()
      .pipeThrough(new DecompressionStream("deflate"));
    return new Response(stream).arrayBuffer();
  }

  // A channel (layout: bearingsonly.replay): four byte planes of zigzag-mapped
  // differences along the steps, summed back and divided by the quanta (then exp()).
  function decodeChannel(ch) {
    var jobs = [inflate(ch.data)];
    if (ch.missing) { jobs.push(inflate(ch.missing)); }
    return Promise.all(jobs).then(function (bufs) {
      var b = new Uint8Array(bufs[0]);
      var m = b.length / 4;
      var n = ch.shape[ch.shape.length - 1];
      var out = new Float64Array(m);
      for (var row = 0; row < m; row += n) {
        var acc = 0;
        for (var k = row; k < row + n; k++) {
          var z = (b[k] | b[m + k] << 8 | b[2 * m + k] << 16 | b[3 * m + k] << 24) >>> 0;
          acc += (z & 1) ? -(z + 1) / 2 : z / 2;
          out[k] = ch.log ? Math.exp(acc / ch.quanta) : acc / ch.quanta;
        }
      }
      if (bufs.length > 1) {
        var mask = new Uint8Array(bufs[1]);
        for (var i = 0; i < mask.length; i++) { if (mask[i]) { out[i] = NaN; } }
      }
      return { shape: ch.shape, values: out };
    });
  }

  // ------------------------------------------------------------------ helpers

  function fmtKm(v) {
    if (!isFinite(v)) { return "n/a"; }
    var a = Math.abs(v);
    if (a >= 100) { return v.toFixed(1) + " km"; }
    if (a >= 1) { return v.toFixed(2) + " km"; }
    return v.toPrecision(3) + " km";
  }

  // Rounded once, to the step's precision (tenths for a fractional step), before the
  // split into minutes and seconds: 59.5 s is "59.5 s (0:59.5)", never "0:60".
  function fmtTime(t, decimals) {
    var f = Math.pow(10, decimals), v = Math.round(t * f) / f;
    var m = Math.floor(v / 60), s = Math.round((v - 60 * m) * f) / f;
    return v.toFixed(decimals) + " s (" + m + ":" + (s < 10 ? "0" : "") +
      s.toFixed(decimals) + ")";
  }

  function tickDecimals(tick) { return Math.max(0, -Math.floor(Math.log10(tick) + 1e-9)); }

  function deg(rad) { return rad * 180 / Math.PI; }

  function niceStep(span) {
    var p = Math.pow(10, Math.floor(Math.log10(span)));
    var m = span / p;
    return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
  }

  function rgba(hex, alpha) {
    var v = parseInt(hex.slice(1), 16);
    return "rgba(" + (v >> 16 & 255) + "," + (v >> 8 & 255) + "," + (v & 255) + "," + alpha + ")";
  }

  // ------------------------------------------------------------------ the replay

  function start(P, C, level) {
    var K = P.steps;
    var R = P.runs.length;
    var nCases = P.cases.length;
    var map = root.querySelector("canvas[data-role=map]");
    var chart = root.querySelector("canvas[data-role=chart]");
    var ui = {
      play: root.querySelector("[data-role=play]"),
      speed: root.querySelector("[data-role=speed]"),
      step: root.querySelector("[data-role=step]"),
      kase: root.querySelector("[data-role=case]"),
      run: root.querySelector("[data-role=run]"),
      compare: root.querySelector("[data-role=compare]"),
      fit: root.querySelector("[data-role=fit]")
    };
    var legend = {
      observer: root.querySelector("[data-key=observer]"),
      others: root.querySelector("[data-key=others]")
    };
    // As many decimals as the step times need (0 for whole seconds, at most 3).
    var timeDecimals = [0, 1, 2, 3].find(function (d) {
      var f = Math.pow(10, d);
      return P.time_s.every(function (t) { return Math.abs(t * f - Math.round(t * f)) < 1e-6; });
    });
    if (timeDecimals === undefined) { timeDecimals = 3; }
    var readout = {};
    root.querySelectorAll("[data-readout]").forEach(function (el) {
      readout[el.dataset.readout] = el;
    });
    var S = {
      c: 0, r: 0, k: 0, playing: false, speed: Number(ui.speed.value), carry: 0,
      last: null, view: null, compare: nCases > 1
    };

    function get(name, c, r, k) {
      var ch = C[name];
      var cc = ch.shape[0] === 1 ? 0 : c;
      return ch.values[(cc * R + r) * (K + 1) + k];
    }

    function point(name, c, r, k) {
      return [get(name + "_x", c, r, k), get(name + "_y", c, r, k)];
    }

    // Selectors.
    P.cases.forEach(function (cs, i) { ui.kase.add(new Option(cs.label, String(i))); });
    P.runs.forEach(function (run, i) { ui.run.add(new Option("run " + run, String(i))); });
    ui.compare.checked = S.compare;
    ui.compare.disabled = nCases < 2;
    var filters = [];
    P.cases.forEach(function (cs) {
      if (filters.indexOf(cs.filter) < 0) { filters.push(cs.filter); }
    });
    var DASHES = [[], [6, 3], [2, 3]];
    var primary = P.cases.findIndex(function (cs) {
      return cs.strategy === "mdp" && cs.filter === "ckf";
    });
    S.c = primary >= 0 ? primary : 0;
    ui.kase.value = String(S.c);

    // Potential background: a grey raster whose alpha is the stored level, built once.
    var shade = null;
    if (level) {
      var pot = P.potential;
      shade = document.createElement("canvas");
      shade.width = pot.nx;
      shade.height = pot.ny;
      var g = shade.getContext("2d");
      var img = g.createImageData(pot.nx, pot.ny);
      for (var i = 0; i < level.length; i++) {
        img.data[4 * i] = 60; img.data[4 * i + 1] = 60; img.data[4 * i + 2] = 60;
        img.data[4 * i + 3] = Math.round(level[i] * 0.4);
      }
      g.putImageData(img, 0, 0);
    }

    // ---------------------------------------------------------------- view

    var W = 0, H = 0, dpr = 1;

    function resize() {
      dpr = window.devicePixelRatio || 1;
      [map, chart].forEach(function (cv) {
        var box = cv.getBoundingClientRect();
        cv.width = Math.max(1, Math.round(box.width * dpr));
        cv.height = Math.max(1, Math.round(box.height * dpr));
      });
      var box = map.getBoundingClientRect();
      W = box.width; H = box.height;
      if (!S.view) { fit(); }
    }

    function fit() {
      var e = P.extent;
      var s = Math.min(W / (e[1] - e[0]), H / (e[3] - e[2]));
      S.view = { cx: (e[0] + e[1]) / 2, cy: (e[2] + e[3]) / 2, s: s > 0 ? s : 1 };
    }

    function sx(x) { return (x - S.view.cx) * S.view.s + W / 2; }
    function sy(y) { return H / 2 - (y - S.view.cy) * S.view.s; }
    function wx(px) { return (px - W / 2) / S.view.s + S.view.cx; }
    function wy(py) { return (H / 2 - py) / S.view.s + S.view.cy; }

    // ---------------------------------------------------------------- drawing

    function path(g, name, c, r, k) {
      g.beginPath();
      for (var i = 0; i <= k; i++) {
        var p = point(name, c, r, i);
        if (i === 0) { g.moveTo(sx(p[0]), sy(p[1])); } else { g.lineTo(sx(p[0]), sy(p[1])); }
      }
      g.stroke();
    }

    function drawGrid(g) {
      var step = niceStep(90 / S.view.s);
      var x0 = wx(0), x1 = wx(W), y0 = wy(H), y1 = wy(0);
      g.strokeStyle = "#eee"; g.lineWidth = 1; g.fillStyle = "#888";
      g.font = "10px sans-serif";
      g.beginPath();
      var x, y;
      for (x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
        g.moveTo(Math.round(sx(x)) + 0.5, 0); g.lineTo(Math.round(sx(x)) + 0.5, H);
      }
      for (y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
        g.moveTo(0, Math.round(sy(y)) + 0.5); g.lineTo(W, Math.round(sy(y)) + 0.5);
      }
      g.stroke();
      var digits = Math.max(0, -Math.floor(Math.log10(step)));
      for (x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
        g.fillText(x.toFixed(digits), sx(x) + 2, H - 4);
      }
      for (y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
        g.fillText(y.toFixed(digits), 2, sy(y) - 2);
      }
      g.fillText("x east, y north (km)", W - 110, 12);
    }

    function drawThreats(g) {
      if (shade) {
        var e = P.potential.extent;
        g.imageSmoothingEnabled = true;
        g.drawImage(shade, sx(e[0]), sy(e[3]), (e[1] - e[0]) * S.view.s,
          (e[3] - e[2]) * S.view.s);
      }
      P.threats.forEach(function (t) {
        var x = sx(t.x), y = sy(t.y);
        g.setLineDash([3, 4]); g.strokeStyle = "#888"; g.lineWidth = 1;
        g.beginPath(); g.arc(x, y, t.d_lim * S.view.s, 0, 2 * Math.PI); g.stroke();
        g.setLineDash([]);
        if (t.keepout > 0) {
          g.fillStyle = "rgba(85,85,85,0.35)"; g.strokeStyle = "#000"; g.lineWidth = 0.8;
          g.beginPath(); g.arc(x, y, t.keepout * S.view.s, 0, 2 * Math.PI);
          g.fill(); g.stroke();
        }
        g.strokeStyle = "#555"; g.lineWidth = 1.5;
        g.beginPath(); g.moveTo(x - 4, y - 4); g.lineTo(x + 4, y + 4);
        g.moveTo(x - 4, y + 4); g.lineTo(x + 4, y - 4); g.stroke();
      });
      drawGoal(g);
    }

    // The [mission] waypoint: its radius and a star; filled once the observer of the
    // drawn run is inside the radius at or before the deadline (its arrival).
    function drawGoal(g) {
      var q = P.goal;
      if (!q) { return; }
      var x = sx(q.x), y = sy(q.y);
      g.strokeStyle = "#e6ab02"; g.lineWidth = 1.5;
      g.beginPath(); g.arc(x, y, Math.max(q.radius * S.view.s, 3), 0, 2 * Math.PI); g.stroke();
      var arrived = false;
      for (var k = 0; k <= S.k && P.time_s[k] <= q.arrive_by_s + 1e-9; k++) {
        var p = point("observer", S.c, S.r, k);
        if (Math.hypot(p[0] - q.x, p[1] - q.y) <= q.radius) { arrived = true; break; }
      }
      root.dataset.goalArrived = arrived ? "true" : "false";
      g.beginPath();
      for (var i = 0; i < 10; i++) {
        var a = -Math.PI / 2 + i * Math.PI / 5, rr = i % 2 ? 3 : 8;
        g.lineTo(x + rr * Math.cos(a), y + rr * Math.sin(a));
      }
      g.closePath();
      g.fillStyle = arrived ? "#e6ab02" : "#fff"; g.fill(); g.stroke();
    }

    function observerGlyph(g, p, course, fill, size) {
      var x = sx(p[0]), y = sy(p[1]);
      var ux = Math.cos(course), uy = -Math.sin(course);  // screen y points down
      g.fillStyle = fill; g.strokeStyle = "#000"; g.lineWidth = 1;
      g.beginPath();
      g.moveTo(x + size * ux, y + size * uy);
      g.lineTo(x - 0.6 * size * ux - 0.6 * size * uy, y - 0.6 * size * uy + 0.6 * size * ux);
      g.lineTo(x - 0.6 * size * ux + 0.6 * size * uy, y - 0.6 * size * uy - 0.6 * size * ux);
      g.closePath(); g.fill(); g.stroke();
    }

    function drawScaleBar(g) {
      var km = niceStep(120 / S.view.s);
      var len = km * S.view.s;
      g.strokeStyle = "#000"; g.lineWidth = 2; g.fillStyle = "#000";
      g.beginPath(); g.moveTo(40, H - 22); g.lineTo(40 + len, H - 22); g.stroke();
      g.font = "11px sans-serif";
      g.fillText((km >= 1 ? km : km.toPrecision(1)) + " km", 40, H - 27);
    }

    function drawMap() {
      var g = map.getContext("2d");
      g.setTransform(dpr, 0, 0, dpr, 0, 0);
      g.fillStyle = "#fff"; g.fillRect(0, 0, W, H);
      drawGrid(g);
      drawThreats(g);
      var c = S.c, r = S.r, k = S.k;
      var colour = P.cases[c].colour;
      g.lineJoin = "round";

      if (S.compare) {
        for (var o = 0; o < nCases; o++) {
          if (o === c) { continue; }
          // Cases of one strategy share its colour: the filter sets the dash.
          g.strokeStyle = rgba(P.cases[o].colour, 0.55); g.lineWidth = 1.3;
          g.setLineDash(DASHES[filters.indexOf(P.cases[o].filter) % DASHES.length]);
          path(g, "observer", o, r, k);
          g.setLineDash([]);
          var q = point("observer", o, r, k);
          observerGlyph(g, q, get("course", o, r, k), rgba(P.cases[o].colour, 0.6), 6);
          g.fillStyle = "#333"; g.font = "10px sans-serif";
          g.fillText(P.cases[o].label, sx(q[0]) + 8, sy(q[1]) + 12);
        }
      }
      g.strokeStyle = "#d62728"; g.lineWidth = 1.6;
      path(g, "truth", c, r, k);
      g.strokeStyle = "#000"; g.lineWidth = 0.9; g.setLineDash([5, 3]);
      path(g, "estimate", c, r, k);
      g.setLineDash([]);
      var names = P.targets || [];
      var others = [];
      for (var t = 1; t < names.length; t++) {  // the other targets: paths, marks, names
        g.strokeStyle = "#d62728"; g.lineWidth = 1.2;
        path(g, "truth" + t, c, r, k);
        g.strokeStyle = "#000"; g.lineWidth = 0.8; g.setLineDash([5, 3]);
        path(g, "estimate" + t, c, r, k);
        g.setLineDash([]);
        var tt = point("truth" + t, c, r, k), et = point("estimate" + t, c, r, k);
        g.fillStyle = "#d62728"; g.strokeStyle = "#fff"; g.lineWidth = 1;
        g.beginPath(); g.arc(sx(tt[0]), sy(tt[1]), 4, 0, 2 * Math.PI); g.fill(); g.stroke();
        g.strokeStyle = "#000"; g.lineWidth = 1.5;
        g.beginPath(); g.moveTo(sx(et[0]) - 5, sy(et[1])); g.lineTo(sx(et[0]) + 5, sy(et[1]));
        g.moveTo(sx(et[0]), sy(et[1]) - 5); g.lineTo(sx(et[0]), sy(et[1]) + 5); g.stroke();
        g.fillStyle = "#333"; g.font = "10px sans-serif";
        g.fillText(names[t], sx(tt[0]) + 7, sy(tt[1]) - 7);
        others.push({ name: names[t], x: tt[0], y: tt[1], px: sx(tt[0]), py: sy(tt[1]) });
      }
      if (names.length > 1) {
        var t0 = point("truth", c, r, k);
        g.fillStyle = "#333"; g.font = "10px sans-serif";
        g.fillText(names[0] + " (readouts, ellipse)", sx(t0[0]) + 7, sy(t0[1]) - 7);
      }
      g.strokeStyle = colour; g.lineWidth = 2.2;
      path(g, "observer", c, r, k);

      var obs = point("observer", c, r, k);
      var truth = point("truth", c, r, k);
      var est = point("estimate", c, r, k);
      if (k < K) {  // the leg commanded at this step: where the observer is at k + 1
        var nxt = point("observer", c, r, k + 1);
        g.setLineDash([2, 3]); g.strokeStyle = colour; g.lineWidth = 2;
        g.beginPath(); g.moveTo(sx(obs[0]), sy(obs[1])); g.lineTo(sx(nxt[0]), sy(nxt[1]));
        g.stroke(); g.setLineDash([]);
      }
      var theta = get("bearing", c, r, k);
      if (isFinite(theta)) {  // a ray along the bearing, out past the edge of the view
        var L = 2 * (W + H) / S.view.s;
        g.strokeStyle = "rgba(31,119,180,0.85)"; g.lineWidth = 1.2;
        g.beginPath(); g.moveTo(sx(obs[0]), sy(obs[1]));
        g.lineTo(sx(obs[0] + L * Math.sin(theta)), sy(obs[1] + L * Math.cos(theta)));
        g.stroke();
      }
      var a = get("ellipse_a", c, r, k), b = get("ellipse_b", c, r, k);
      var phi = get("ellipse_angle", c, r, k);
      g.save();
      g.translate(sx(est[0]), sy(est[1]));
      g.rotate(-phi);  // counter-clockwise in the world is clockwise on the screen
      g.beginPath(); g.ellipse(0, 0, Math.max(a * S.view.s, 0.5), Math.max(b * S.view.s, 0.5),
        0, 0, 2 * Math.PI);
      g.fillStyle = "rgba(0,0,0,0.08)"; g.fill();
      g.strokeStyle = "#000"; g.lineWidth = 1.2; g.stroke();
      g.restore();

      g.fillStyle = "#d62728"; g.strokeStyle = "#fff"; g.lineWidth = 1;
      g.beginPath(); g.arc(sx(truth[0]), sy(truth[1]), 5, 0, 2 * Math.PI); g.fill(); g.stroke();
      g.strokeStyle = "#000"; g.lineWidth = 2;
      var ex = sx(est[0]), ey = sy(est[1]);
      g.beginPath(); g.moveTo(ex - 6, ey); g.lineTo(ex + 6, ey);
      g.moveTo(ex, ey - 6); g.lineTo(ex, ey + 6); g.stroke();
      observerGlyph(g, obs, get("course", c, r, k), colour, 10);
      drawScaleBar(g);
      return { obs: obs, truth: truth, est: est, a: a, b: b, theta: theta, others: others };
    }

    function drawChart(err) {
      var g = chart.getContext("2d");
      var box = chart.getBoundingClientRect();
      var w = box.width, h = box.height;
      g.setTransform(dpr, 0, 0, dpr, 0, 0);
      g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
      var series = [
        { v: P.series.rmse[S.c], colour: "#777", dash: [] },
        { v: P.series.pcrlb[S.c], colour: P.cases[S.c].colour, dash: [6, 3] },
        { v: err, colour: "#000", dash: [] }
      ];
      var lo = Infinity, hi = -Infinity;
      series.forEach(function (s) {
        for (var i = 0; i <= K; i++) {
          var v = s.v[i];
          if (v > 0 && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
        }
      });
      if (!(hi > lo)) { hi = lo * 10 || 10; lo = hi / 10; }
      var l0 = Math.floor(Math.log10(lo)), l1 = Math.ceil(Math.log10(hi));
      if (l1 === l0) { l1 += 1; }
      var left = 46, right = 8, top = 8, bottom = 22;
      var T = P.time_s[K] || 1;
      function cx(t) { return left + (w - left - right) * t / T; }
      function cy(v) { return top + (h - top - bottom) * (l1 - Math.log10(v)) / (l1 - l0); }
      g.font = "10px sans-serif"; g.fillStyle = "#555"; g.strokeStyle = "#eee"; g.lineWidth = 1;
      for (var d = l0; d <= l1; d++) {
        g.beginPath(); g.moveTo(left, cy(Math.pow(10, d))); g.lineTo(w - right, cy(Math.pow(10, d)));
        g.stroke();
        g.fillText(Math.pow(10, d) >= 1 ? String(Math.pow(10, d)) : "1e" + d, 4, cy(Math.pow(10, d)) + 3);
      }
      var tick = niceStep(T / 60 / 6);  // minutes
      g.textAlign = "center";
      var ticks = [];
      for (var t = 0; t <= T / 60 + 1e-9; t += tick) {
        var label = t.toFixed(tickDecimals(tick)) + " min";
        ticks.push(label);
        var half = g.measureText(label).width / 2;
        g.fillText(label, Math.min(Math.max(cx(60 * t), half), w - half), h - 6);
      }
      root.dataset.chartTicks = ticks.join("|");
      g.textAlign = "start";
      g.fillText("km (log)", left + 4, top + 10);
      series.forEach(function (s) {
        g.strokeStyle = s.colour; g.lineWidth = 1.4; g.setLineDash(s.dash);
        g.beginPath();
        var pen = false;
        for (var i = 0; i <= K; i++) {
          var v = s.v[i];
          if (!(v > 0 && isFinite(v))) { pen = false; continue; }
          var X = cx(P.time_s[i]), Y = cy(v);
          if (pen) { g.lineTo(X, Y); } else { g.moveTo(X, Y); pen = true; }
        }
        g.stroke();
      });
      g.setLineDash([]);
      g.strokeStyle = "#1f77b4"; g.lineWidth = 1.5;
      g.beginPath(); g.moveTo(cx(P.time_s[S.k]), top); g.lineTo(cx(P.time_s[S.k]), h - bottom);
      g.stroke();
      g.fillStyle = "rgba(255,255,255,0.85)"; g.fillRect(w - 336, top, 330, 14);
      g.fillStyle = "#000";
      g.fillText("this run's position error", w - 330, top + 10);
      g.fillStyle = "#777";
      g.fillText("RMSE, all " + P.runs_total + " runs", w - 200, top + 10);
      g.fillStyle = P.cases[S.c].colour;
      g.fillText("PCRLB (dashed)", w - 95, top + 10);
    }

    function errorSeries() {
      var out = new Float64Array(K + 1);
      for (var i = 0; i <= K; i++) {
        var t = point("truth", S.c, S.r, i), e = point("estimate", S.c, S.r, i);
        out[i] = Math.hypot(e[0] - t[0], e[1] - t[1]);
      }
      return out;
    }

    function nearestThreat(p) {
      var best = null;
      P.threats.forEach(function (t) {
        var d = Math.hypot(p[0] - t.x, p[1] - t.y);
        if (!best || d < best.d) { best = { d: d, clear: d - t.keepout, keepout: t.keepout }; }
      });
      return best;
    }

    function render() {
      var st = drawMap();
      var err = errorSeries();
      drawChart(err);
      var k = S.k, c = S.c, r = S.r;
      var range = Math.hypot(st.truth[0] - st.obs[0], st.truth[1] - st.obs[1]);
      var pcrlb = get("pcrlb", c, r, k);
      readout.time.textContent = fmtTime(P.time_s[k], timeDecimals) + ", step " + k + " of " + K;
      readout.range.textContent = fmtKm(range);
      readout.error.textContent = fmtKm(err[k]);
      readout.pcrlb.textContent = fmtKm(pcrlb);
      readout.ellipse.textContent = fmtKm(st.a) + " × " + fmtKm(st.b);
      var near = nearestThreat(st.obs);
      if (near) {
        readout.threat.textContent = fmtKm(near.d) + " from its centre" +
          (near.keepout > 0 ? ", " + fmtKm(near.clear) + " outside its keep-out" : "");
        readout.threat.classList.toggle("bo-alarm", near.keepout > 0 && near.clear < 0);
      } else {
        readout.threat.textContent = "no threats";
      }
      readout.course.textContent = deg(get("course", c, r, k)).toFixed(1) +
        "° counter-clockwise from east";
      readout.bearing.textContent = isFinite(st.theta)
        ? deg(st.theta).toFixed(2) + "° clockwise from north" : "none at step 0";
      ui.step.value = String(k);
      // The legend's observer swatch is the drawn case's colour; "others" the others'.
      if (legend.observer) { legend.observer.style.background = P.cases[c].colour; }
      if (legend.others) {
        var rest = P.cases.filter(function (_, i) { return i !== c; }).slice(0, 2)
          .map(function (o) { return o.colour; });
        legend.others.style.background = rest.length > 1
          ? "linear-gradient(90deg, " + rest[0] + " 50%, " + rest[1] + " 50%)" : rest[0];
      }
      ui.play.textContent = S.playing ? "❚❚ pause" : "▶ play";
      ui.play.setAttribute("aria-label", S.playing ? "pause" : "play");
      var ds = root.dataset;
      ds.case = String(c);
      ds.caseLabel = P.cases[c].label;
      ds.run = String(P.runs[r]);
      ds.step = String(k);
      ds.timeS = String(P.time_s[k]);
      ds.playing = S.playing ? "1" : "0";
      ds.observerX = String(st.obs[0]); ds.observerY = String(st.obs[1]);
      ds.truthX = String(st.truth[0]); ds.truthY = String(st.truth[1]);
      ds.estimateX = String(st.est[0]); ds.estimateY = String(st.est[1]);
      ds.observerPx = String(sx(st.obs[0])); ds.observerPy = String(sy(st.obs[1]));
      ds.estimatePx = String(sx(st.est[0])); ds.estimatePy = String(sy(st.est[1]));
      // Several targets: the others' true positions (km) and canvas pixels.
      ds.otherTargets = JSON.stringify(st.others);
      ds.rangeKm = String(range); ds.errorKm = String(err[k]); ds.pcrlbKm = String(pcrlb);
      ds.threatKm = near ? String(near.d) : "";
    }

    // ---------------------------------------------------------------- playing

    function setPlaying(on) {
      if (on && S.k >= K) { S.k = 0; }  // play from the start once at the end
      S.playing = on;
      S.carry = 0;
      S.last = null;
      render();
      if (on) { requestAnimationFrame(tick); }
    }

    function tick(now) {
      if (!S.playing) { return; }
      if (S.last !== null) {
        S.carry += (now - S.last) / 1000 * S.speed;
        var n = Math.floor(S.carry);
        if (n > 0) {
          S.carry -= n;
          S.k = Math.min(K, S.k + n);
          if (S.k >= K) { S.playing = false; }
          render();
        }
      }
      S.last = now;
      if (S.playing) { requestAnimationFrame(tick); }
    }

    // ---------------------------------------------------------------- events

    ui.play.addEventListener("click", function () { setPlaying(!S.playing); });
    ui.speed.addEventListener("change", function () { S.speed = Number(ui.speed.value); });
    ui.step.addEventListener("input", function () { S.k = Number(ui.step.value); render(); });
    ui.kase.addEventListener("change", function () { S.c = Number(ui.kase.value); render(); });
    ui.run.addEventListener("change", function () { S.r = Number(ui.run.value); render(); });
    ui.compare.addEventListener("change", function () {
      S.compare = ui.compare.checked; render();
    });
    ui.fit.addEventListener("click", function () { fit(); render(); });

    function zoomAt(px, py, factor) {
      var x = wx(px), y = wy(py);
      S.view.s *= factor;
      S.view.cx = x - (px - W / 2) / S.view.s;
      S.view.cy = y + (py - H / 2) / S.view.s;
      render();
    }

    map.addEventListener("wheel", function (ev) {
      ev.preventDefault();
      var box = map.getBoundingClientRect();
      zoomAt(ev.clientX - box.left, ev.clientY - box.top, Math.pow(1.0015, -ev.deltaY));
    }, { passive: false });
    var drag = null;
    map.addEventListener("pointerdown", function (ev) {
      drag = { x: ev.clientX, y: ev.clientY, cx: S.view.cx, cy: S.view.cy };
      map.setPointerCapture(ev.pointerId);
      map.classList.add("bo-dragging");
    });
    map.addEventListener("pointermove", function (ev) {
      if (!drag) { return; }
      S.view.cx = drag.cx - (ev.clientX - drag.x) / S.view.s;
      S.view.cy = drag.cy + (ev.clientY - drag.y) / S.view.s;
      render();
    });
    function endDrag() { drag = null; map.classList.remove("bo-dragging"); }
    map.addEventListener("pointerup", endDrag);
    map.addEventListener("pointercancel", endDrag);
    map.addEventListener("dblclick", function () { fit(); render(); });
    map.addEventListener("keydown", function (ev) {
      var handled = true;
      if (ev.key === " ") { setPlaying(!S.playing); }
      else if (ev.key === "ArrowRight") { S.k = Math.min(K, S.k + 1); render(); }
      else if (ev.key === "ArrowLeft") { S.k = Math.max(0, S.k - 1); render(); }
      else if (ev.key === "+" || ev.key === "=") { zoomAt(W / 2, H / 2, 1.25); }
      else if (ev.key === "-") { zoomAt(W / 2, H / 2, 0.8); }
      else { handled = false; }
      if (handled) { ev.preventDefault(); }
    });
    window.addEventListener("resize", function () { resize(); render(); });

    resize();
    render();
    status.textContent = "Drag to pan, wheel to zoom, double-click to fit; with the map " +
      "focused, arrow keys step and space plays.";
    root.dataset.ready = "1";
  }

  // ------------------------------------------------------------------ start-up

  var P;
  try {
    P = JSON.parse(source.textContent);
  } catch (e) {
    fail("the embedded data cannot be read", e);
    return;
  }
  if (typeof DecompressionStream === "undefined") {
    fail("this browser has no DecompressionStream (Chromium 80, Firefox 113, Safari 16.4 " +
      "or later are needed)");
    return;
  }
  var names = Object.keys(P.channels);
  var jobs = names.map(function (n) { return decodeChannel(P.channels[n]); });
  if (P.potential) { jobs.push(inflate(P.potential.data)); }
  Promise.all(jobs).then(function (out) {
    var C = {};
    names.forEach(function (n, i) { C[n] = out[i]; });
    var level = P.potential ? new Uint8Array(out[names.length]) : null;
    start(P, C, level);
  }, function (e) { fail("the embedded data cannot be decoded", e); })
    .catch(function (e) { fail("the replay failed to start", e); });
})();
