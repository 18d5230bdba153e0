/* pcshape viewer: a small self-contained point-cloud renderer (WebGL, 2D-canvas fallback).
 *
 * Part of pcshape (MIT licence). Embedded verbatim into every HTML file written by
 * `pcshape view`, so the page needs no network. Reads its data from the JSON element
 * #pcshape-data (see pcshape/viewer/__init__.py for the format).
 *
 * URL hash options (also for tests and shared links):
 *   #field=NAME&renderer=2d|webgl&yaw=DEG&pitch=DEG&zoom=F&size=F&range=full
 */
(function () {
  "use strict";

  var BG = [246, 246, 246];
  var GREY = [184, 184, 184];

  // ------------------------------------------------------------------ data
  function decode(b64, Type) {
    var bin = atob(b64), n = bin.length, bytes = new Uint8Array(n);
    for (var i = 0; i < n; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }

  // ------------------------------------------------------------------ 4x4 matrices (column-major)
  function mul(a, b) {
    var o = new Float32Array(16);
    for (var c = 0; c < 4; c++)
      for (var r = 0; r < 4; r++) {
        var s = 0;
        for (var k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    return o;
  }
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1,
                             0, 0, 2 * far * near * nf, 0]);
  }
  function rotX(a) {
    var c = Math.cos(a), s = Math.sin(a);
    return new Float32Array([1, 0, 0, 0, 0, c, s, 0, 0, -s, c, 0, 0, 0, 0, 1]);
  }
  function rotY(a) {
    var c = Math.cos(a), s = Math.sin(a);
    return new Float32Array([c, 0, -s, 0, 0, 1, 0, 0, s, 0, c, 0, 0, 0, 0, 1]);
  }
  function translate(x, y, z) {
    return new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, x, y, z, 1]);
  }
  function scale(s) {
    return new Float32Array([s, 0, 0, 0, 0, s, 0, 0, 0, 0, s, 0, 0, 0, 0, 1]);
  }
  // bring the data's vertical axis to screen-up (y)
  function upMatrix(up) {
    if (up === "z") return rotX(-Math.PI / 2);
    if (up === "-z") return rotX(Math.PI / 2);
    // a depth camera's frame (y down, z away from the camera): turned half about x, the
    // first view is the camera's own
    if (up === "-y") return rotX(Math.PI);
    if (up === "x") return new Float32Array([0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
    if (up === "-x") return new Float32Array([0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
    return new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
  }

  // ------------------------------------------------------------------ colours
  function fieldColors(field, n, palette, lut, full) {
    var out = new Uint8Array(n * 3), i, v;
    if (field.kind === "rgb") { out.set(field.values); return out; }
    if (field.kind === "categorical") {
      // values are codes: the rank of the label (its palette colour), or < 0 for unassigned
      for (i = 0; i < n; i++) {
        v = field.values[i];
        var c = v >= 0 ? palette[v % palette.length] : GREY;
        out[3 * i] = c[0]; out[3 * i + 1] = c[1]; out[3 * i + 2] = c[2];
      }
      return out;
    }
    // values are stored as (v - offset) / scale: compare them with the range in those units,
    // which stay near 1 where the true ones would overflow (|v| near 1e308)
    var off = field.offset || 0, sc = field.scale || 1;
    var lo = ((full ? field.min : field.lo) - off) / sc, hi = ((full ? field.max : field.hi) - off) / sc;
    var span = (hi - lo) || 1, last = lut.length - 1;
    for (i = 0; i < n; i++) {
      v = field.values[i];
      var col = GREY;
      if (isFinite(v)) {
        var t = Math.round((v - lo) / span * last);
        col = lut[t < 0 ? 0 : (t > last ? last : t)];
      }
      out[3 * i] = col[0]; out[3 * i + 1] = col[1]; out[3 * i + 2] = col[2];
    }
    return out;
  }

  // ------------------------------------------------------------------ renderers
  // points shrink with distance (s is the size at the orbit centre, d its distance)
  var VS = "attribute vec3 p; attribute vec3 c; uniform mat4 m; uniform float s; uniform float d;" +
           "varying vec3 vc; void main(){ gl_Position = m * vec4(p, 1.0);" +
           " gl_PointSize = max(s * d / gl_Position.w, 1.0);" +
           // depth cue: the shape lies within distance d +- 1 of the camera; far side darker
           " vc = c * (1.0 - 0.3 * clamp((gl_Position.w - d + 1.0) * 0.5, 0.0, 1.0)); }";
  var FS = "precision mediump float; varying vec3 vc;" +
           "void main(){ vec2 d = gl_PointCoord * 2.0 - 1.0; float r2 = dot(d, d);" +
           " if (r2 > 1.0) discard; gl_FragColor = vec4(vc * (1.0 - 0.15 * r2), 1.0); }";

  function WebGLRenderer(canvas, positions) {
    var gl = canvas.getContext("webgl", {preserveDrawingBuffer: true, antialias: false}) ||
             canvas.getContext("experimental-webgl", {preserveDrawingBuffer: true});
    if (!gl) throw new Error("no WebGL");
    function shader(type, src) {
      var s = gl.createShader(type);
      gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      return s;
    }
    var prog = gl.createProgram();
    gl.attachShader(prog, shader(gl.VERTEX_SHADER, VS));
    gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
    gl.useProgram(prog);
    var locP = gl.getAttribLocation(prog, "p"), locC = gl.getAttribLocation(prog, "c");
    var locM = gl.getUniformLocation(prog, "m"), locS = gl.getUniformLocation(prog, "s");
    var locD = gl.getUniformLocation(prog, "d");
    var pbuf = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, pbuf);
    gl.bufferData(gl.ARRAY_BUFFER, positions, gl.STATIC_DRAW);
    gl.enableVertexAttribArray(locP);
    gl.vertexAttribPointer(locP, 3, gl.FLOAT, false, 0, 0);
    var cbuf = gl.createBuffer();
    var n = positions.length / 3;
    var range = gl.getParameter(gl.ALIASED_POINT_SIZE_RANGE);
    this.name = "webgl";
    this.setColors = function (rgb) {
      gl.bindBuffer(gl.ARRAY_BUFFER, cbuf);
      gl.bufferData(gl.ARRAY_BUFFER, rgb, gl.STATIC_DRAW);
      gl.enableVertexAttribArray(locC);
      gl.vertexAttribPointer(locC, 3, gl.UNSIGNED_BYTE, true, 0, 0);
    };
    this.draw = function (mvp, sizePx, dist) {
      gl.uniform1f(locD, dist);
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(BG[0] / 255, BG[1] / 255, BG[2] / 255, 1);
      gl.enable(gl.DEPTH_TEST);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.uniformMatrix4fv(locM, false, mvp);
      gl.uniform1f(locS, Math.min(Math.max(sizePx, range[0]), range[1]));
      gl.drawArrays(gl.POINTS, 0, n);
    };
  }

  // A z-buffered software renderer for browsers without WebGL (square points).
  function CanvasRenderer(canvas, positions) {
    var ctx = canvas.getContext("2d"), colors = null, n = positions.length / 3;
    this.name = "2d";
    this.setColors = function (rgb) { colors = rgb; };
    this.draw = function (mvp, sizePx, dist) {
      var W = canvas.width, H = canvas.height, img = ctx.createImageData(W, H), px = img.data;
      var zbuf = new Float32Array(W * H), i, k;
      for (k = 0; k < W * H; k++) {
        zbuf[k] = Infinity; px[4 * k] = BG[0]; px[4 * k + 1] = BG[1]; px[4 * k + 2] = BG[2];
        px[4 * k + 3] = 255;
      }
      var half = Math.max(0, Math.round(sizePx / 2 - 0.5)), m = mvp;
      for (i = 0; i < n; i++) {
        var x = positions[3 * i], y = positions[3 * i + 1], z = positions[3 * i + 2];
        var w = m[3] * x + m[7] * y + m[11] * z + m[15];
        if (w <= 0) continue;
        var sx = Math.round(((m[0] * x + m[4] * y + m[8] * z + m[12]) / w + 1) * 0.5 * W);
        var sy = Math.round((1 - (m[1] * x + m[5] * y + m[9] * z + m[13]) / w) * 0.5 * H);
        var d = (m[2] * x + m[6] * y + m[10] * z + m[14]) / w;
        var cue = 1 - 0.3 * Math.min(Math.max((w - dist + 1) * 0.5, 0), 1);
        var cr = colors[3 * i] * cue, cg = colors[3 * i + 1] * cue, cb = colors[3 * i + 2] * cue;
        for (var yy = sy - half; yy <= sy + half; yy++) {
          if (yy < 0 || yy >= H) continue;
          for (var xx = sx - half; xx <= sx + half; xx++) {
            if (xx < 0 || xx >= W) continue;
            k = yy * W + xx;
            if (d < zbuf[k]) {
              zbuf[k] = d;
              px[4 * k] = cr; px[4 * k + 1] = cg; px[4 * k + 2] = cb;
            }
          }
        }
      }
      ctx.putImageData(img, 0, 0);
    };
  }

  // ------------------------------------------------------------------ the viewer
  function parseHash() {
    var out = {}, h = (window.location.hash || "").replace(/^#/, "");
    h.split("&").forEach(function (kv) {
      if (!kv) return;
      var i = kv.indexOf("=");
      out[decodeURIComponent(i < 0 ? kv : kv.slice(0, i))] = i < 0 ? "" : decodeURIComponent(kv.slice(i + 1));
    });
    return out;
  }

  // v with the digits that resolve `step` (a GPS time 1.7e9 + 12.345 s read "1.7000e+9" with
  // a fixed 5 digits), trailing zeros dropped
  function fmtStep(v, step) {
    if (typeof v !== "number" || !isFinite(v)) return String(v);
    if (v === 0) return "0";
    if (v === Math.round(v) && step >= 0.5 && Math.abs(v) < 1e21) return String(v);
    var p = step > 0 && isFinite(step) ? Math.floor(Math.log10(Math.abs(v) / step)) + 1 : 7;
    var s = v.toPrecision(Math.min(Math.max(p, 3), 17));
    return s.replace(/(\.\d*?)0+(e|$)/, "$1$2").replace(/\.(e|$)/, "$1");
  }
  // a field's value as the file has it: labels from their table, scalars un-scaled
  function trueValue(f, i) {
    var v = f.values[i];
    if (f.kind === "categorical") return v >= 0 ? f.labels[v] : f.unassignedValues[-1 - v];
    return v * f.scale + f.offset;
  }
  function fmtValue(f, i) {
    if (f.kind === "rgb") return [f.values[3 * i], f.values[3 * i + 1], f.values[3 * i + 2]].join(" ");
    if (f.kind === "categorical") return String(trueValue(f, i));
    return fmtStep(trueValue(f, i), f.scale * Math.pow(2, -23));
  }
  // a legend's range end: digits enough to tell the ends apart
  function fmtTick(f, v) {
    var span = f.max - f.min;
    return fmtStep(v, span > 0 && isFinite(span) ? span / 1000 : f.scale * Math.pow(2, -23));
  }

  function start() {
    var data = JSON.parse(document.getElementById("pcshape-data").textContent);
    var opts = parseHash();
    var pos = decode(data.points, Float32Array), n = pos.length / 3;
    var index = data.index ? decode(data.index, Uint32Array) : null;
    var fields = data.fields.map(function (f) {
      var Type = f.kind === "rgb" ? Uint8Array : f.kind === "categorical"
                 ? (f.codes === "int32" ? Int32Array : Int16Array) : Float32Array;
      return {name: f.name, kind: f.kind, min: f.min, max: f.max, lo: f.lo, hi: f.hi,
              offset: f.offset || 0, scale: f.scale || 1, labels: f.labels || [],
              unassignedValues: f.unassigned || [], values: decode(f.data, Type)};
    });

    // centre and scale to the unit ball once: the camera works in those units
    var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity], i, a;
    for (i = 0; i < n; i++) for (a = 0; a < 3; a++) {
      var v = pos[3 * i + a];
      if (v < lo[a]) lo[a] = v;
      if (v > hi[a]) hi[a] = v;
    }
    var ctr = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2], r2max = 0;
    for (i = 0; i < n; i++) {
      var dx = pos[3 * i] - ctr[0], dy = pos[3 * i + 1] - ctr[1], dz = pos[3 * i + 2] - ctr[2];
      r2max = Math.max(r2max, dx * dx + dy * dy + dz * dz);
    }
    var modelScale = 1 / (Math.sqrt(r2max) || 1);
    var model = mul(upMatrix(data.up), mul(scale(modelScale),
                                           translate(-ctr[0], -ctr[1], -ctr[2])));

    var canvas = document.getElementById("view"), overlay = document.getElementById("overlay");
    var renderer = null;
    if (opts.renderer !== "2d") {
      try { renderer = new WebGLRenderer(canvas, pos); } catch (e) { renderer = null; }
    }
    if (!renderer) {
      // a canvas that failed to give WebGL may still give 2D only if it is fresh
      var fresh = canvas.cloneNode(false);
      canvas.parentNode.replaceChild(fresh, canvas);
      canvas = fresh;
      renderer = new CanvasRenderer(canvas, pos);
    }

    var FOV = 30 * Math.PI / 180, DIST0 = 1.08 / Math.sin(FOV / 2);
    var cam = {yaw: parseFloat(opts.yaw || "35") * Math.PI / 180,
               pitch: parseFloat(opts.pitch || "20") * Math.PI / 180,
               dist: DIST0 / parseFloat(opts.zoom || "1"), panX: 0, panY: 0,
               size: parseFloat(opts.size || "1")};
    var state = {field: -1, picked: -1, mvp: null, sizePx: 1, frames: 0};
    var sel = document.getElementById("field"), legend = document.getElementById("legend");
    var info = document.getElementById("info"), fullRange = document.getElementById("full");
    fullRange.checked = opts.range === "full";

    fields.forEach(function (f, k) {
      var o = document.createElement("option");
      o.value = f.name; o.textContent = f.name + (f.kind === "categorical" ? " (labels)" : "");
      sel.appendChild(o);
    });
    if (!fields.length) {
      var o = document.createElement("option");
      o.textContent = "(no per-point fields)"; sel.appendChild(o); sel.disabled = true;
    }
    document.getElementById("title").textContent = data.title;
    document.getElementById("note").textContent = data.note || "";

    function resize() {
      var dpr = window.devicePixelRatio || 1, w = canvas.clientWidth, h = canvas.clientHeight;
      canvas.width = Math.max(1, Math.round(w * dpr)); canvas.height = Math.max(1, Math.round(h * dpr));
      overlay.width = canvas.width; overlay.height = canvas.height;
    }

    function matrix() {
      var aspect = canvas.width / canvas.height;
      var view = mul(translate(cam.panX, cam.panY, -cam.dist), mul(rotX(cam.pitch), rotY(-cam.yaw)));
      return mul(perspective(FOV, aspect, Math.max(cam.dist - 1.5, 0.01), cam.dist + 1.5),
                 mul(view, model));
    }

    // point diameter: 2.4x the (generous) point spacing measured at write time, so the surface
    // closes and the far side does not show through; the slider scales it
    var spacing = data.spacing * modelScale;
    function pointSize() {
      var pxPerUnit = canvas.height / (2 * cam.dist * Math.tan(FOV / 2));
      var base = spacing > 0 ? 2.4 * spacing * pxPerUnit
                             : 0.7 * canvas.height / Math.sqrt(Math.max(n, 1)) * (DIST0 / cam.dist);
      return Math.max(base, 1.5) * cam.size;
    }

    function project(i, m) {
      var x = pos[3 * i], y = pos[3 * i + 1], z = pos[3 * i + 2];
      var w = m[3] * x + m[7] * y + m[11] * z + m[15];
      return [((m[0] * x + m[4] * y + m[8] * z + m[12]) / w + 1) * 0.5 * canvas.width,
              (1 - (m[1] * x + m[5] * y + m[9] * z + m[13]) / w) * 0.5 * canvas.height,
              (m[2] * x + m[6] * y + m[10] * z + m[14]) / w, w];
    }

    function drawOverlay() {
      var ctx = overlay.getContext("2d");
      ctx.clearRect(0, 0, overlay.width, overlay.height);
      if (state.picked < 0) return;
      var p = project(state.picked, state.mvp), r = Math.max(6, state.sizePx * 1.5);
      ctx.lineWidth = 2; ctx.strokeStyle = "#000";
      ctx.beginPath(); ctx.arc(p[0], p[1], r, 0, 2 * Math.PI); ctx.stroke();
      ctx.strokeStyle = "#fff"; ctx.lineWidth = 1;
      ctx.beginPath(); ctx.arc(p[0], p[1], r + 2, 0, 2 * Math.PI); ctx.stroke();
    }

    var pending = false;
    function render() {
      state.mvp = matrix(); state.sizePx = pointSize();
      renderer.draw(state.mvp, state.sizePx, cam.dist);
      drawOverlay();
      state.frames++;
      document.body.setAttribute("data-frames", String(state.frames));
    }
    function schedule() {
      if (pending) return;
      pending = true;
      window.requestAnimationFrame(function () { pending = false; render(); });
    }

    function showLegend(f) {
      legend.innerHTML = "";
      if (!f) return;
      var head = document.createElement("div");
      head.className = "lh"; head.textContent = f.name; legend.appendChild(head);
      if (f.kind === "scalar") {
        var bar = document.createElement("canvas"), lut = data.colormap;
        bar.width = lut.length; bar.height = 1; bar.className = "bar";
        var bctx = bar.getContext("2d"), img = bctx.createImageData(lut.length, 1);
        for (var k = 0; k < lut.length; k++) {
          img.data[4 * k] = lut[k][0]; img.data[4 * k + 1] = lut[k][1];
          img.data[4 * k + 2] = lut[k][2]; img.data[4 * k + 3] = 255;
        }
        bctx.putImageData(img, 0, 0);
        legend.appendChild(bar);
        var ticks = document.createElement("div");
        ticks.className = "ticks";
        var full = fullRange.checked || (f.lo <= f.min && f.hi >= f.max);
        ticks.innerHTML = "<span>" + (full ? fmtTick(f, f.min) : "&le; " + fmtTick(f, f.lo)) +
                          "</span><span>" + (full ? fmtTick(f, f.max) : "&ge; " + fmtTick(f, f.hi)) +
                          "</span>";
        if (!full) {
          var cap = document.createElement("div");
          cap.className = "cap";
          cap.textContent = "colours: " + data.clip + "% clipped at each end; values " +
                            fmtTick(f, f.min) + " to " + fmtTick(f, f.max);
          legend.appendChild(ticks); legend.appendChild(cap); return;
        }
        legend.appendChild(ticks);
      } else if (f.kind === "categorical") {
        var shown = f.labels.slice(0, 24);
        shown.forEach(function (lab, k) {
          var row = document.createElement("div"), sw = document.createElement("span");
          var c = data.palette[k % data.palette.length];
          sw.className = "sw"; sw.style.background = "rgb(" + c.join(",") + ")";
          row.appendChild(sw); row.appendChild(document.createTextNode(" " + String(lab)));
          legend.appendChild(row);
        });
        if (f.labels.length > shown.length) {
          var more = document.createElement("div");
          more.textContent = "... " + f.labels.length + " labels in all"; legend.appendChild(more);
        }
        if (f.unassigned) {
          var row2 = document.createElement("div"), sw2 = document.createElement("span");
          sw2.className = "sw"; sw2.style.background = "rgb(" + GREY.join(",") + ")";
          // the values drawn grey: negative labels, NaN, inf
          var un = f.unassignedValues.slice(0, 6).map(String).join(", ") +
                   (f.unassignedValues.length > 6 ? ", ..." : "");
          row2.appendChild(sw2); row2.appendChild(document.createTextNode(" unassigned (" + un + ")"));
          legend.appendChild(row2);
        }
      } else {
        legend.appendChild(document.createTextNode("colours from the file"));
      }
    }

    function setField(name) {
      var k = -1;
      for (var j = 0; j < fields.length; j++) if (fields[j].name === name) k = j;
      if (k < 0 && fields.length) k = 0;
      state.field = k;
      var rgb;
      if (k >= 0) {
        fields[k].unassigned = false;
        if (fields[k].kind === "categorical")
          for (var q = 0; q < n; q++) if (fields[k].values[q] < 0) { fields[k].unassigned = true; break; }
        rgb = fieldColors(fields[k], n, data.palette, data.colormap, fullRange.checked);
        sel.value = fields[k].name;
      } else {
        rgb = new Uint8Array(n * 3);
        for (var t = 0; t < n; t++) { rgb[3 * t] = 140; rgb[3 * t + 1] = 168; rgb[3 * t + 2] = 204; }
      }
      renderer.setColors(rgb);
      showLegend(k >= 0 ? fields[k] : null);
      document.body.setAttribute("data-field", k >= 0 ? fields[k].name : "");
      if (state.picked >= 0) showPick(state.picked);
      render();
    }

    function showPick(i) {
      state.picked = i;
      if (i < 0) { info.textContent = "click a point to see its values"; return; }
      // the stored coordinates are (position - offset) / scale: show the file's own
      var sc = data.scale || 1, off = data.offset || [0, 0, 0], step = sc * Math.pow(2, -23);
      var lines = ["point " + (index ? index[i] : i),
                   "x " + fmtStep(pos[3 * i] * sc + off[0], step) +
                   "  y " + fmtStep(pos[3 * i + 1] * sc + off[1], step) +
                   "  z " + fmtStep(pos[3 * i + 2] * sc + off[2], step)];
      fields.forEach(function (f) {
        lines.push(f.name + ": " + fmtValue(f, i));
      });
      info.textContent = lines.join("\n");
      document.body.setAttribute("data-picked", String(index ? index[i] : i));
    }

    // the front-most point within a few pixels of (x, y) in canvas pixels, or -1
    function pick(x, y) {
      var m = state.mvp, radius = Math.max(4, state.sizePx * 0.75), best = -1, bestD = Infinity;
      for (var j = 0; j < n; j++) {
        var p = project(j, m);
        if (p[3] <= 0) continue;
        var ddx = p[0] - x, ddy = p[1] - y;
        if (ddx * ddx + ddy * ddy <= radius * radius && p[2] < bestD) { bestD = p[2]; best = j; }
      }
      return best;
    }

    // ---------------------------------------------------------------- interaction
    var drag = null;
    canvas.addEventListener("pointerdown", function (e) {
      drag = {x: e.clientX, y: e.clientY, moved: false, pan: e.shiftKey || e.button === 2};
      canvas.setPointerCapture && canvas.setPointerCapture(e.pointerId);
    });
    canvas.addEventListener("pointermove", function (e) {
      if (!drag) return;
      var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
      if (!drag.moved) return;
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) {
        var k = 2 * cam.dist * Math.tan(FOV / 2) / canvas.clientHeight;
        cam.panX += dx * k; cam.panY -= dy * k;
      } else {
        cam.yaw -= dx * 0.01;
        cam.pitch = Math.max(-1.55, Math.min(1.55, cam.pitch + dy * 0.01));
      }
      schedule();
    });
    canvas.addEventListener("pointerup", function (e) {
      if (drag && !drag.moved) {
        var rect = canvas.getBoundingClientRect(), dpr = canvas.width / rect.width;
        showPick(pick((e.clientX - rect.left) * dpr, (e.clientY - rect.top) * dpr));
        drawOverlay();
      }
      drag = null;
    });
    canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
    canvas.addEventListener("wheel", function (e) {
      e.preventDefault();
      cam.dist = Math.max(0.2, Math.min(50, cam.dist * Math.exp(e.deltaY * 0.001)));
      schedule();
    }, {passive: false});
    sel.addEventListener("change", function () { setField(sel.value); });
    fullRange.addEventListener("change", function () { setField(sel.value); });
    document.getElementById("size").addEventListener("input", function (e) {
      cam.size = parseFloat(e.target.value); schedule();
    });
    document.getElementById("reset").addEventListener("click", function () {
      cam.yaw = 35 * Math.PI / 180; cam.pitch = 20 * Math.PI / 180; cam.dist = DIST0;
      cam.panX = cam.panY = 0; schedule();
    });
    document.getElementById("save").addEventListener("click", function () {
      render();
      var a = document.createElement("a");
      a.href = canvas.toDataURL("image/png"); a.download = (data.title || "pcshape") + ".png";
      document.body.appendChild(a); a.click(); a.remove();
    });
    window.addEventListener("resize", function () { resize(); schedule(); });
    // a new #field=...&yaw=... applies like a fresh open of the page
    window.addEventListener("hashchange", function () { window.location.reload(); });

    document.getElementById("size").value = String(cam.size);
    resize();
    showPick(-1);
    setField(opts.field !== undefined ? opts.field : (data.initial || (fields[0] && fields[0].name)));
    document.body.setAttribute("data-renderer", renderer.name);
    document.body.setAttribute("data-points", String(n));
    document.body.setAttribute("data-ready", "1");
    // a small handle for scripts and tests; the page itself needs none of it
    window.pcshapeViewer = {setField: setField, pick: pick, showPick: showPick, render: render,
                            value: function (name, i) {
                              for (var j = 0; j < fields.length; j++)
                                if (fields[j].name === name) return trueValue(fields[j], i);
                            },
                            project: function (i) { return project(i, state.mvp); },
                            state: state, camera: cam, renderer: renderer.name, fields: fields};
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
