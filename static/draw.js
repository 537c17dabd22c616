// The clip page: play once (no controls, no pausing or seeking), draw guesses on the video.
"use strict";
(() => {
  const data = JSON.parse(document.getElementById("view-data").textContent);
  const video = document.getElementById("clip");
  const canvas = document.getElementById("overlay");
  const stage = document.getElementById("stage");
  const next = document.getElementById("next");
  const hint = document.getElementById("hint");
  const status = document.getElementById("status");
  const tap = document.getElementById("tap");
  const ctx = canvas.getContext("2d");
  stage.style.setProperty("--arw", data.width);
  stage.style.setProperty("--arh", data.height);

  let started = false, ended = false, failed = false, lastTime = 0, frameTime = null;
  let stroke = null, lastStroke = null, guess = null, guessUuid = null;
  const strokeUrl = "/api/views/" + data.key + "/strokes";
  // The server takes up to 5,000 points; a long stroke is thinned evenly (ends kept).
  const MAX_POINTS = 1000;

  // Video time of the frame on screen (requestVideoFrameCallback), else currentTime.
  if ("requestVideoFrameCallback" in HTMLVideoElement.prototype) {
    const onFrame = (now, meta) => { frameTime = meta.mediaTime; video.requestVideoFrameCallback(onFrame); };
    video.requestVideoFrameCallback(onFrame);
  }
  const videoTime = () => (ended || frameTime === null ? video.currentTime : frameTime);

  function start() {
    tap.hidden = true;
    video.play().then(() => { started = true; }).catch(() => { tap.hidden = failed; });
  }
  tap.addEventListener("click", start);
  // The server's clock of this view starts when the video plays (a browser buffers a few
  // seconds first): told once, through the outbox, so it arrives before any stroke.
  let told = false;
  video.addEventListener("playing", () => {
    started = true; tap.hidden = true;
    if (!told) { told = true; Outbox.push("/api/views/" + data.key + "/playing", {}); }
  });
  video.addEventListener("timeupdate", () => { if (!video.seeking) lastTime = video.currentTime; });
  video.addEventListener("pause", () => { if (!video.ended) video.play().catch(() => { tap.hidden = failed; }); });
  video.addEventListener("seeking", () => { if (Math.abs(video.currentTime - lastTime) > 0.3) video.currentTime = lastTime; });
  video.addEventListener("ended", () => { ended = true; update(); });
  video.addEventListener("contextmenu", (e) => e.preventDefault());
  // A video that cannot be shown (its file gone from the server, a network failure, a
  // browser that cannot play it): the participant may reload to try again, or go on
  // without it; the server marks the view (left out as unwatched).
  video.addEventListener("error", () => {
    if (ended) return;
    failed = true; tap.hidden = true;
    status.textContent = t("The video could not be loaded. Reload the page to try again, or go on without it: this clip will be left out.");
    next.textContent = t("Go on without this video");
    update();
  });

  function resize() {
    const r = window.devicePixelRatio || 1;
    canvas.width = Math.round(canvas.clientWidth * r);
    canvas.height = Math.round(canvas.clientHeight * r);
    ctx.setTransform(r, 0, 0, r, 0, 0);
    draw();
  }
  window.addEventListener("resize", resize);

  const scale = () => [canvas.clientWidth / data.width, canvas.clientHeight / data.height];

  // Same rule as study.protocol.resolve_guess: the enclosed goal nearest the centroid, else the nearest.
  function inside(pt, poly) {
    let c = false;
    for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
      const [xi, yi] = poly[i], [xj, yj] = poly[j];
      if ((yi > pt[1]) !== (yj > pt[1]) && pt[0] < xi + ((pt[1] - yi) * (xj - xi)) / (yj - yi)) c = !c;
    }
    return c;
  }
  function resolve(points) {
    const [sx, sy] = scale();
    const pts = points.map((p) => [p[0] / sx, p[1] / sy]);
    const cx = pts.reduce((a, p) => a + p[0], 0) / pts.length, cy = pts.reduce((a, p) => a + p[1], 0) / pts.length;
    const dist = data.goals.map((g) => Math.hypot(g[0] - cx, g[1] - cy));
    let best = null;
    data.goals.forEach((g, i) => { if (pts.length >= 3 && inside(g, pts) && (best === null || dist[i] < dist[best])) best = i; });
    if (best !== null) return best;
    return dist.indexOf(Math.min(...dist));
  }

  function draw() {
    ctx.clearRect(0, 0, canvas.clientWidth, canvas.clientHeight);
    const [sx, sy] = scale();
    if (guess !== null) {
      const g = data.goals[guess];
      ctx.lineWidth = 4; ctx.strokeStyle = "#ffd400";
      ctx.beginPath(); ctx.arc(g[0] * sx, g[1] * sy, Math.max(12, 0.035 * canvas.clientHeight), 0, 2 * Math.PI); ctx.stroke();
    }
    if (revealed()) {  // practice only: the ball the robot was reaching for
      const g = data.goals[data.answer];
      ctx.lineWidth = 4; ctx.strokeStyle = "#18c964"; ctx.setLineDash([8, 5]);
      ctx.beginPath(); ctx.arc(g[0] * sx, g[1] * sy, Math.max(18, 0.05 * canvas.clientHeight), 0, 2 * Math.PI); ctx.stroke();
      ctx.setLineDash([]);
    }
    const s = stroke || lastStroke;
    if (s && s.length) {
      ctx.lineWidth = 3; ctx.strokeStyle = "rgba(255, 212, 0, 0.8)"; ctx.lineJoin = "round";
      ctx.beginPath(); ctx.moveTo(s[0][0], s[0][1]);
      s.forEach((p) => ctx.lineTo(p[0], p[1])); ctx.stroke();
    }
  }

  // The practice clip's answer, once the participant has guessed and the video has ended.
  const revealed = () => data.answer !== undefined && guess !== null && ended;

  function update() {
    next.disabled = !failed && !(guess !== null && ended);
    if (failed) hint.textContent = "";
    else if (guess === null) hint.textContent = t("Draw a circle around the ball you think the robot is reaching for.");
    else if (!ended) hint.textContent = t("You can change your guess by drawing again. Next unlocks when the video ends.");
    else if (revealed()) hint.textContent = guess === data.answer
      ? t("The robot was reaching for the ball in the green dashed ring: you got it. Press Next to begin the study.")
      : t("The robot was reaching for the ball in the green dashed ring, not the one you chose. Press Next to begin the study.");
    else hint.textContent = t("Happy with your guess? Press Next (or draw again to change it).");
    draw();
  }

  const point = (e) => {
    const r = canvas.getBoundingClientRect();
    return [e.clientX - r.left, e.clientY - r.top, videoTime(), Date.now()];
  };
  canvas.addEventListener("pointerdown", (e) => {
    if (!started) { start(); return; }
    e.preventDefault();
    canvas.setPointerCapture(e.pointerId);
    stroke = [point(e)];
    draw();
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!stroke) return;
    const events = e.getCoalescedEvents ? e.getCoalescedEvents() : [e];
    events.forEach((ev) => stroke.push(point(ev)));
    draw();
  });
  // A canonical UUID v4 also where crypto.randomUUID is missing (it needs HTTPS).
  function newUuid() {
    if (crypto.randomUUID) return crypto.randomUUID();
    const b = crypto.getRandomValues(new Uint8Array(16));
    b[6] = (b[6] & 0x0f) | 0x40; b[8] = (b[8] & 0x3f) | 0x80;
    const h = Array.from(b, (x) => x.toString(16).padStart(2, "0")).join("");
    return h.slice(0, 8) + "-" + h.slice(8, 12) + "-" + h.slice(12, 16) + "-" + h.slice(16, 20) + "-" + h.slice(20);
  }
  function thin(points) {
    if (points.length <= MAX_POINTS) return points;
    const step = (points.length - 1) / (MAX_POINTS - 1);
    return Array.from({ length: MAX_POINTS }, (_, k) => points[Math.round(k * step)]);
  }
  // Same rule as the server (flow.stroke_span): a stroke smaller than this is a tap.
  function span(points) {
    const xs = points.map((p) => p[0]), ys = points.map((p) => p[1]);
    return Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys));
  }
  function notSaved(message) {
    guess = null; guessUuid = null; lastStroke = null;
    draw(); update();
    status.textContent = message;
  }
  function finish(e) {
    if (!stroke) return;
    if (e && e.type === "pointerup") stroke.push(point(e));
    const points = thin(stroke);
    stroke = null;
    const display = [canvas.clientWidth, canvas.clientHeight];
    if (display[0] < 1 || display[1] < 1) { notSaved(t("Not saved: the video is not visible. Please draw again.")); return; }
    const uuid = newUuid();
    const tap = span(points) < data.min_stroke_px;
    if (tap) {
      draw();
      hint.textContent = t("That was a tap. Draw a circle around the ball you think the robot is reaching for.");
    } else {
      lastStroke = points; guess = resolve(points); guessUuid = uuid;
      status.textContent = "";
      draw(); update();
    }
    Outbox.push(strokeUrl, {
      uuid, points, display, client_goal: tap ? null : guess, client_time: new Date().toISOString(),
    });
  }
  canvas.addEventListener("pointerup", finish);
  canvas.addEventListener("pointercancel", finish);

  Outbox.onChange((state, left, ev, code) => {
    if (state === "refused" && ev && ev.url === strokeUrl) {
      if (ev.body.uuid === guessUuid) notSaved(t("Your drawing was not saved (%(code)s). Please draw your guess again.", { code }));
      return;
    }
    if (state === "retrying") {
      status.textContent = t("Connection problem: your drawing is kept and will be sent (%(left)s waiting)…", { left });
      status.dataset.connection = "1";  // cleared once the queue is through, whatever the language
    }
    else if (state === "sent" || state === "idle") { if (status.dataset.connection) { status.textContent = ""; delete status.dataset.connection; } }
  });

  next.addEventListener("click", async () => {
    next.disabled = true;
    status.textContent = t("Saving…");
    await Outbox.drained();
    for (let wait = 1000; ; wait = Math.min(wait * 2, 30000)) {
      try {
        const r = await fetch("/api/views/" + data.key + (failed ? "/failed" : "/complete"), { method: "POST", credentials: "same-origin" });
        if (r.ok) { window.location.assign(data.next); return; }
        if (r.status >= 400 && r.status < 500) {
          const body = await r.json().catch(() => ({}));
          status.textContent = body.detail || t("Please draw your guess again.");
          next.disabled = false;
          return;
        }
      } catch (e) { /* offline: retry */ }
      status.textContent = t("Connection problem: retrying…"); status.dataset.connection = "1";
      await new Promise((res) => setTimeout(res, wait));
    }
  });

  resize(); update(); start();
})();
