// The jaxtalk page: POST /api/stream, play the fragmented mp4 through Media Source Extensions as it
// arrives, draw the phones, visemes and words of the X-Jaxtalk-Timeline header under the video, and
// offer the received bytes as a download. No framework, no build step.
"use strict";

const $ = (id) => document.getElementById(id);
const form = $("form"), video = $("video"), speak = $("speak"), statusLine = $("status"),
  errorBox = $("error"), download = $("download"), stats = $("stats"), playhead = $("playhead");

// What the tests and the benchmark read: the last utterance's timings and A/V sync.
window.jaxtalk = { state: "loading", timeline: null, stats: {}, errors: [] };

let voices = [];
let current = null; // {timeline, segments, url}

async function getJSON(path) {
  const response = await fetch(path);
  if (!response.ok) throw new Error(`${path}: HTTP ${response.status}`);
  return response.json();
}

function fill(select, items, selected) {
  select.replaceChildren(...items.map(([value, label]) => {
    const option = document.createElement("option");
    option.value = value;
    option.textContent = label;
    option.selected = value === selected;
    return option;
  }));
}

async function init() {
  const [heads, voiceList] = await Promise.all([getJSON("/api/heads"), getJSON("/api/voices")]);
  voices = voiceList.voices;
  fill($("voice"), voices.map((v) => [v.id, v.label]), voiceList.default);
  fill($("head"), heads.heads.map((h) => [h.name, `${h.name} (${h.size[0]}²)`]), heads.default);
  fill($("mode"), heads.modes.map((m) => [m, m]), heads.default_mode);
  $("text").maxLength = voiceList.max_chars;
  $("rate").min = voiceList.rate.min;
  $("rate").max = voiceList.rate.max;
  $("voice").addEventListener("change", syncRate);
  $("rate").addEventListener("input", () => { $("rate-value").value = $("rate").value; });
  syncRate();
  window.jaxtalk.state = "ready";
}

function syncRate() {
  const voice = voices.find((v) => v.id === $("voice").value);
  $("rate").disabled = !(voice && voice.rate);
}

function request() {
  const body = {
    text: $("text").value,
    voice: $("voice").value,
    head: $("head").value,
    mode: $("mode").value,
    motion: $("motion").value,
    blinks: $("blinks").checked ? "on" : "off",
  };
  if (!$("rate").disabled) body.rate = Number($("rate").value);
  return body;
}

function showError(message, field) {
  errorBox.textContent = message;
  errorBox.hidden = false;
  const input = field && document.querySelector(`[name="${field}"]`);
  if (input) input.classList.add("invalid");
  window.jaxtalk.state = "error";
}

function clearError() {
  errorBox.hidden = true;
  errorBox.textContent = "";
  for (const el of document.querySelectorAll(".invalid")) el.classList.remove("invalid");
}

// ---------------------------------------------------------------- the timeline
function hue(name) {
  let h = 0;
  for (const ch of name) h = (h * 31 + ch.charCodeAt(0)) % 360;
  return h;
}

function drawTimeline(timeline) {
  const duration = timeline.metadata.duration;
  const place = (track, items, label, cls) => {
    const segs = items.map((item) => {
      const el = document.createElement("div");
      el.className = "seg" + (cls ? " " + cls(item) : "");
      el.style.left = `${(100 * item.start) / duration}%`;
      el.style.width = `${(100 * (item.end - item.start)) / duration}%`;
      el.textContent = label(item);
      el.title = `${label(item)}  ${item.start.toFixed(2)}–${item.end.toFixed(2)} s`;
      el.dataset.start = item.start;
      el.dataset.end = item.end;
      return el;
    });
    $(track).replaceChildren(...segs);
    return segs;
  };
  const sil = (p) => (p.phone === "SIL" ? "sil" : "");
  const segments = [
    ...place("words-track", timeline.words, (w) => w.word),
    ...place("phones-track", timeline.phones, (p) => p.phone, sil),
    ...place("visemes-track", timeline.phones, (p) => p.visemeClass, sil),
  ];
  for (const el of $("visemes-track").children) {
    if (!el.classList.contains("sil")) el.style.background = `hsl(${hue(el.textContent)} 60% 86%)`;
  }
  return segments;
}

function follow() {
  if (current) {
    const t = video.currentTime, duration = current.timeline.metadata.duration;
    const track = $("phones-track");
    playhead.style.left = `calc(${track.offsetLeft}px + ${Math.min(1, t / duration)} * ${track.offsetWidth}px)`;
    for (const el of current.segments) {
      el.classList.toggle("active", t >= Number(el.dataset.start) && t < Number(el.dataset.end));
    }
  }
  requestAnimationFrame(follow);
}

// ---------------------------------------------------------------- A/V sync, measured while playing
// Each presented frame's media time against the audio-driven playback clock at the moment it is
// shown: their difference is how far the picture is from the sound.
function measureSync(run) {
  if (!("requestVideoFrameCallback" in HTMLVideoElement.prototype)) return;
  const offsets = [];
  run.sync = offsets;
  const onFrame = (now, meta) => {
    if (run !== current) return;
    if (!video.paused) {
      const clock = video.currentTime + Math.max(0, meta.expectedDisplayTime - now) / 1000;
      offsets.push(meta.mediaTime - clock);
    }
    if (!video.ended) video.requestVideoFrameCallback(onFrame);
  };
  video.requestVideoFrameCallback(onFrame);
}

function summariseSync(offsets) {
  if (!offsets || offsets.length === 0) return null;
  const ms = offsets.map((x) => 1000 * x);
  const abs = ms.map(Math.abs).sort((a, b) => a - b);
  return {
    frames: ms.length,
    meanMs: ms.reduce((a, b) => a + b, 0) / ms.length,
    p95AbsMs: abs[Math.min(abs.length - 1, Math.floor(0.95 * abs.length))],
    maxAbsMs: abs[abs.length - 1],
  };
}

// ---------------------------------------------------------------- speaking
async function say(event) {
  event.preventDefault();
  clearError();
  speak.disabled = true;
  download.classList.add("disabled");
  download.setAttribute("aria-disabled", "true");
  window.jaxtalk.state = "requesting";
  const started = performance.now();
  let response;
  try {
    response = await fetch("/api/stream", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(request()),
    });
  } catch (err) {
    showError(`The server cannot be reached: ${err.message}`);
    speak.disabled = false;
    return;
  }
  if (!response.ok) {
    let message = `HTTP ${response.status}`, field = null;
    try {
      const body = await response.json();
      message = body.error || message;
      field = body.field;
    } catch (err) { /* not JSON: the status line says it */ }
    showError(message, field);
    statusLine.textContent = "";
    speak.disabled = false;
    return;
  }
  const timeline = JSON.parse(response.headers.get("X-Jaxtalk-Timeline"));
  const mime = response.headers.get("X-Jaxtalk-Mime");
  const run = { timeline, segments: drawTimeline(timeline), started };
  current = run;
  window.jaxtalk.timeline = timeline;
  window.jaxtalk.stats = { headersMs: performance.now() - started };
  statusLine.textContent = `${timeline.phones.length} phones, ${timeline.metadata.duration.toFixed(2)} s …`;
  try {
    await play(run, response, mime);
  } catch (err) {
    showError(`The video stopped: ${err.message}`);
  }
  speak.disabled = false;
}

async function play(run, response, mime) {
  if (!window.MediaSource || !MediaSource.isTypeSupported(mime)) {
    // no streaming here: play the whole file once it has arrived
    const blob = await response.blob();
    finish(run, blob);
    video.src = run.url;
    await video.play();
    return;
  }
  const source = new MediaSource();
  video.src = URL.createObjectURL(source);
  await new Promise((resolve) => source.addEventListener("sourceopen", resolve, { once: true }));
  const buffer = source.addSourceBuffer(mime);
  const appended = () => new Promise((resolve, reject) => {
    buffer.addEventListener("updateend", resolve, { once: true });
    buffer.addEventListener("error", () => reject(new Error("the browser could not read the stream")), { once: true });
  });
  const chunks = [];
  const reader = response.body.getReader();
  let first = true;
  video.addEventListener("playing", () => {
    if (run === current && window.jaxtalk.stats.playingMs === undefined) {
      window.jaxtalk.stats.playingMs = performance.now() - run.started;
      window.jaxtalk.state = "playing";
    }
  }, { once: true });
  video.addEventListener("ended", () => {
    if (run !== current) return;
    window.jaxtalk.stats.sync = summariseSync(run.sync);
    window.jaxtalk.state = "ended";
    showStats();
  }, { once: true });
  measureSync(run);
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    chunks.push(value);
    const wait = appended();
    buffer.appendBuffer(value);
    await wait;
    if (first && buffer.buffered.length > 0) {
      first = false;
      window.jaxtalk.stats.firstFrameMs = performance.now() - run.started;
      video.play().catch((err) => showError(`The browser would not play: ${err.message}`));
    }
  }
  if (source.readyState === "open") source.endOfStream();
  finish(run, new Blob(chunks, { type: "video/mp4" }));
}

function finish(run, blob) {
  if (current && current.url) URL.revokeObjectURL(current.url);
  run.url = URL.createObjectURL(blob);
  download.href = run.url;
  download.classList.remove("disabled");
  download.removeAttribute("aria-disabled");
  window.jaxtalk.stats.bytes = blob.size;
  window.jaxtalk.stats.completeMs = performance.now() - run.started;
  showStats();
}

function showStats() {
  const s = window.jaxtalk.stats, parts = [];
  if (s.firstFrameMs !== undefined) parts.push(`first frame ${s.firstFrameMs.toFixed(0)} ms after Speak`);
  if (s.completeMs !== undefined) parts.push(`whole video ${s.completeMs.toFixed(0)} ms`);
  if (s.sync) parts.push(`A/V offset ${s.sync.meanMs.toFixed(1)} ms (max |${s.sync.maxAbsMs.toFixed(1)}| ms over ${s.sync.frames} frames)`);
  stats.textContent = parts.join(" · ");
  statusLine.textContent = window.jaxtalk.state === "ended" ? "done" : statusLine.textContent;
}

window.addEventListener("error", (e) => window.jaxtalk.errors.push(String(e.message)));
form.addEventListener("submit", say);
requestAnimationFrame(follow);
init().catch((err) => showError(`The page could not load its settings: ${err.message}`));
