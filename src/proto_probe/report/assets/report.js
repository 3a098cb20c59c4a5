// proto-probe HTML report: the timeline, drawn a window at a time from the column data in #tl-data
// (see report/timeline.py for the columns). No network, no library.
(function () {
  "use strict";
  var el = document.getElementById("tl-data");
  var data = el ? JSON.parse(el.textContent) : null;
  if (!data || !data.sessions.length) return;
  var ROW = 26, OVERSCAN = 12, TICKS = 10000;
  var X = { time: 4, seq: 120, conn: 150, client: 210, ctrl: 615, pair: 628, lat: 690, marks: 745, preview: 800 };
  var IDLE = 1.0; // seconds: a silence this long is marked between two rows
  var view = document.getElementById("tl-view");
  var spacer = document.getElementById("tl-spacer");
  var filterSel = document.getElementById("tl-filter");
  var sessionSel = document.getElementById("tl-session");
  var failingBox = document.getElementById("tl-failing");
  var countEl = document.getElementById("tl-count");
  var detail = document.getElementById("tl-detail");
  var S = null, visible = null, pos = null, cols = null, selected = -1, drawn = [-1, -1], pending = false;

  function esc(s) {
    return String(s).replace(/[&<>"]/g, function (c) {
      return { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c];
    });
  }
  function fmtDelay(s) {
    if (s >= 1) return s.toFixed(s >= 10 ? 1 : 2) + " s";
    var ms = s * 1000;
    return (ms >= 10 ? ms.toFixed(1) : ms.toFixed(2)) + " ms";
  }
  function name(i) {
    return i < 0 ? "" : data.commands[i] + (data.names[i] ? " " + data.names[i] : "");
  }

  function pairColumns(s) {
    // greedy interval colouring of request/reply spans, so overlapping exchanges do not share a bracket
    var n = s.seq.length, col = new Int8Array(n), ends = [];
    for (var r = 0; r < n; r++) {
      var q = s.peer[r];
      if (q <= r) continue;
      var c = 0;
      while (c < ends.length && ends[c] >= r) c++;
      if (c >= 6) c = 5;
      ends[c] = q;
      col[r] = col[q] = c;
    }
    return col;
  }

  function useSession(i) {
    S = data.sessions[i];
    cols = pairColumns(S);
    var counts = {};
    for (var r = 0; r < S.cmd.length; r++) if (S.cmd[r] >= 0) counts[S.cmd[r]] = (counts[S.cmd[r]] || 0) + 1;
    var keep = filterSel.value;
    filterSel.length = 1;
    Object.keys(counts)
      .map(Number)
      .sort(function (a, b) { return data.commands[a] < data.commands[b] ? -1 : 1; })
      .forEach(function (c) {
        var o = document.createElement("option");
        o.value = data.commands[c];
        o.textContent = name(c) + " (" + counts[c] + ")";
        filterSel.appendChild(o);
      });
    filterSel.value = keep;
    if (filterSel.value !== keep) filterSel.value = "";
    applyFilter();
  }

  function applyFilter() {
    var word = filterSel.value, only = failingBox.checked, n = S.seq.length;
    var want = word ? data.commands.indexOf(word) : -1;
    var out = new Int32Array(n), k = 0;
    pos = new Int32Array(n).fill(-1);
    for (var r = 0; r < n; r++) {
      if (want >= 0) {
        var p = S.peer[r];
        if (S.cmd[r] !== want && (p < 0 || S.cmd[p] !== want)) continue;
      }
      if (only && !S.flag[r]) continue;
      pos[r] = k;
      out[k++] = r;
    }
    visible = out.subarray(0, k);
    spacer.style.height = Math.max(k * ROW, ROW) + "px";
    countEl.textContent = k.toLocaleString("en") + " of " + n.toLocaleString("en") + " records";
    drawn = [-1, -1];
    draw();
  }

  function preview(r) {
    var i = S.pl[r];
    if (i === -2) return "(payload not embedded)";
    if (i < 0) return "";
    var t = data.payloads[i];
    return t.length > 70 ? t.slice(0, 70) + "\u2026" : t;
  }

  function rowSvg(k, r) {
    var y = k * ROW, mid = y + 17, d = S.dir[r], kind = S.kind[r], flag = S.flag[r], out = [];
    if (flag) out.push('<rect class="bg' + (flag & 1 ? 1 : 2) + '" x="0" y="' + y + '" width="1180" height="' + ROW + '"/>');
    if (r === selected) out.push('<rect class="bgsel" x="1" y="' + (y + 1) + '" width="1178" height="' + (ROW - 2) + '"/>');
    if (k > 0) {
      var idle = (S.t[r] - S.t[visible[k - 1]]) / TICKS;
      if (idle >= IDLE) {
        out.push('<line class="idle" x1="' + X.client + '" y1="' + (y + 1) + '" x2="' + X.ctrl + '" y2="' + (y + 1) + '"/>');
        out.push('<text class="idle-t" x="' + (X.client - 6) + '" y="' + (y + 8) + '" text-anchor="end">\u22ef ' + fmtDelay(idle) + " idle</text>");
      }
    }
    var phase = S.phases && S.phases[r];
    if (phase) { // certify: the first record of a phase
      out.push('<line class="phase" x1="0" y1="' + (y + 1) + '" x2="1180" y2="' + (y + 1) + '"/>');
      out.push('<text class="phase-t" x="' + X.preview + '" y="' + (y + 10) + '">phase: ' + esc(phase) + "</text>");
    }
    out.push('<text class="t" x="' + X.time + '" y="' + (mid + 4) + '">+' + (S.t[r] / TICKS).toFixed(4) + " s</text>");
    out.push('<text class="t" x="' + (X.seq + 24) + '" y="' + (mid + 4) + '" text-anchor="end">#' + S.seq[r] + "</text>");
    out.push('<text class="t" x="' + X.conn + '" y="' + (mid + 4) + '">c' + S.conn[r] + "</text>");
    var note = S.notes[r] || "";
    if (d === 2 || kind >= 3) {
      out.push('<line class="' + (kind === 4 ? "gap-line" : "ev-line") + '" x1="' + X.client + '" y1="' + mid + '" x2="' + X.ctrl + '" y2="' + mid + '"/>');
      out.push('<text class="lbl' + (kind === 4 ? " bad" : "") + '" x="' + ((X.client + X.ctrl) / 2) + '" y="' + (mid - 4) + '" text-anchor="middle">' +
        esc((d === 2 ? "connection " : d === 0 ? "client stream: " : "controller stream: ") + note) + "</text>");
    } else {
      var x1 = d === 0 ? X.client : X.ctrl, x2 = d === 0 ? X.ctrl - 6 : X.client + 6;
      var cls = kind === 2 ? "aerr" : "a" + d;
      out.push('<line class="' + cls + '" x1="' + x1 + '" y1="' + mid + '" x2="' + x2 + '" y2="' + mid + '" stroke-width="1.6"/>');
      var h = d === 0 ? -7 : 7;
      out.push('<path class="' + cls + '" d="M' + (x2 + (d === 0 ? 6 : -6)) + " " + mid + " l" + h + " -4 l0 8 z" + '"/>');
      var label = name(S.cmd[r]) || "(no command word)";
      if (kind >= 1 && note) label += " \u2014 " + note;
      out.push('<text class="lbl' + (kind >= 1 ? " bad" : "") + '" x="' + ((X.client + X.ctrl) / 2) + '" y="' + (mid - 4) + '" text-anchor="middle">' + esc(label.length > 70 ? label.slice(0, 70) + "\u2026" : label) + "</text>");
      out.push('<text class="pv" x="' + X.preview + '" y="' + (mid + 4) + '">' + esc(preview(r)) + "</text>");
    }
    var p = S.peer[r];
    if (p >= 0 && S.dir[r] === 1 && p < r) {
      var dt = (S.t[r] - S.t[p]) / TICKS;
      out.push('<text class="lat" x="' + X.lat + '" y="' + (mid + 4) + '">' + fmtDelay(dt) + "</text>");
    }
    var fs = S.findings[r];
    if (fs) out.push('<text class="fn" x="' + X.marks + '" y="' + (mid + 4) + '">' + fs.map(function (n) { return "#" + n; }).join(" ") + "</text>");
    return '<g class="row" data-row="' + r + '" data-seq="' + S.seq[r] + '">' + out.join("") + "</g>";
  }

  function pairSvg(k, r) {
    // a bracket from a request to its reply, drawn by whichever end is in the window first (over the
    // rows, whose shading would hide it)
    var p = S.peer[r];
    if (p < 0 || pos[p] < 0) return "";
    var a = Math.min(k, pos[p]), b = Math.max(k, pos[p]);
    var x = X.pair + cols[Math.min(r, p)] * 9, y1 = a * ROW + 17, y2 = b * ROW + 17;
    var f = S.flag[r] & 1 ? " f1" : S.flag[r] & 2 ? " f2" : "";
    return '<path class="pair' + f + '" d="M' + (X.ctrl + 2) + " " + y1 + " H" + x + " V" + y2 + " H" + (X.ctrl + 2) + '"/>';
  }

  function draw() {
    pending = false;
    // the offset as the browser will clamp it: a filter that shrank the rows may leave scrollTop past
    // their end until the next layout (the window would be drawn empty)
    var top = Math.min(view.scrollTop, Math.max(0, visible.length * ROW - view.clientHeight));
    var first = Math.max(0, Math.floor(top / ROW) - OVERSCAN);
    var last = Math.min(visible.length, Math.ceil((top + view.clientHeight) / ROW) + OVERSCAN);
    if (first === drawn[0] && last === drawn[1]) return;
    drawn = [first, last];
    var rows = [], pairs = [], seen = {};
    for (var k = first; k < last; k++) {
      var r = visible[k];
      rows.push(rowSvg(k, r));
      var p = S.peer[r];
      if (p >= 0) {
        var key = Math.min(r, p);
        if (!seen[key]) { seen[key] = 1; pairs.push(pairSvg(k, r)); }
      }
    }
    var lanes = '<line class="lane" x1="' + X.client + '" y1="' + first * ROW + '" x2="' + X.client + '" y2="' + last * ROW + '"/>' +
      '<line class="lane" x1="' + X.ctrl + '" y1="' + first * ROW + '" x2="' + X.ctrl + '" y2="' + last * ROW + '"/>';
    spacer.innerHTML = '<svg width="1180" height="' + Math.max(visible.length * ROW, ROW) + '" style="top:0">' + lanes + rows.join("") + pairs.join("") + "</svg>";
  }

  function schedule() {
    if (!pending) { pending = true; requestAnimationFrame(draw); }
  }

  function show(r) {
    selected = r;
    var lines = ["frame #" + S.seq[r] + ", connection " + S.conn[r] + ", " +
      ["client \u2192 controller", "controller \u2192 client", "connection"][S.dir[r]] + ", +" + (S.t[r] / TICKS).toFixed(4) + " s"];
    if (S.cmd[r] >= 0) lines.push(name(S.cmd[r]));
    if (S.notes[r]) lines.push(S.notes[r]);
    var i = S.pl[r];
    if (i >= 0) {
      var text = data.payloads[i];
      try { text = JSON.stringify(JSON.parse(text), null, 2); } catch (e) { /* shown as it came */ }
      lines.push(text);
    } else if (i === -2) lines.push("(payload not embedded: the report's payload budget was spent)");
    var p = S.peer[r];
    if (p >= 0) lines.push((S.dir[r] === 0 ? "reply: frame #" : "request: frame #") + S.seq[p] + " (" + fmtDelay(Math.abs(S.t[r] - S.t[p]) / TICKS) + ")");
    detail.hidden = false;
    detail.innerHTML = esc(lines.join("\n")) + (S.findings[r] ? "\nfindings: " + S.findings[r].map(function (n) { return '<a href="#f' + n + '">#' + n + "</a>"; }).join(" ") : "");
    drawn = [-1, -1];
    draw();
  }

  function goTo(sessionIndex, seq) {
    if (data.sessions[sessionIndex] !== S) { sessionSel.value = String(sessionIndex); useSession(sessionIndex); }
    var r = S.seq.indexOf(seq);
    if (r < 0) return;
    if (pos[r] < 0) { filterSel.value = ""; failingBox.checked = false; applyFilter(); }
    document.getElementById("timeline").scrollIntoView();
    view.scrollTop = Math.max(0, pos[r] * ROW - view.clientHeight / 2);
    show(r);
  }

  function route() {
    var h = decodeURIComponent(location.hash.slice(1)), m;
    if ((m = /^tl-(\d+)-(\d+)$/.exec(h))) goTo(Number(m[1]), Number(m[2]));
    else if ((m = /^cmd-(0x[0-9A-Fa-f]{4})$/.exec(h))) {
      failingBox.checked = false;
      filterSel.value = m[1];
      if (filterSel.value !== m[1]) filterSel.value = "";
      applyFilter();
      document.getElementById("timeline").scrollIntoView();
    }
  }

  view.addEventListener("scroll", schedule, { passive: true });
  window.addEventListener("resize", function () { drawn = [-1, -1]; schedule(); });
  filterSel.addEventListener("change", applyFilter);
  failingBox.addEventListener("change", applyFilter);
  sessionSel.addEventListener("change", function () { selected = -1; useSession(Number(sessionSel.value)); });
  view.addEventListener("click", function (ev) {
    var g = ev.target.closest ? ev.target.closest("g.row") : null;
    if (g) show(Number(g.getAttribute("data-row")));
  });
  window.addEventListener("hashchange", route);
  useSession(0);
  route();
  window.protoProbeTimeline = { filter: function (w) { filterSel.value = w; applyFilter(); return visible.length; }, goTo: goTo };
})();
