// Live tracking: stream a local video file or the webcam to WS /v1/streams and draw the returned boxes.
// The protocol is docs/streaming.md; this page keeps at most `queue_size` frames in flight, so the
// service never has to drop one, and draws every answer on the very frame it belongs to.
import { api, apiKey, el, param, readOnly, shell, teamModels } from "/web/app.js";
import { css, trackColor } from "/web/colors.js";

const HEADER_BYTES = 20;

// The binary frame message: "P3DF", version 1, flags 0, 2 reserved bytes, uint32 frame, float64 seconds, JPEG.
function frameMessage(frame, timestamp, jpeg) {
  const out = new Uint8Array(HEADER_BYTES + jpeg.byteLength);
  const view = new DataView(out.buffer);
  out.set([0x50, 0x33, 0x44, 0x46], 0);
  view.setUint8(4, 1);
  view.setUint32(8, frame, true);
  view.setFloat64(12, timestamp, true);
  out.set(new Uint8Array(jpeg), HEADER_BYTES);
  return out;
}

const percentile = (values, p) => {
  if (!values.length) return NaN;
  const sorted = [...values].sort((a, b) => a - b);
  return sorted[Math.min(sorted.length - 1, Math.floor((p / 100) * sorted.length))];
};

class LiveStream {
  constructor(video, canvas, onStats, onLog) {
    Object.assign(this, { video, canvas, onStats, onLog });
    this.grab = document.createElement("canvas");
    this.inFlight = new Map(); // frame -> {sent, bitmap}
    this.latencies = [];
    this.counts = { tracks: 0, dropped: 0, errors: 0 };
    this.frame = 0;
  }

  // Frames are sent at most `settings.maxWidth` wide: the model runs at that size and the bytes stay few.
  start(settings) {
    const scale = Math.min(1, settings.maxWidth / this.video.videoWidth);
    const width = Math.round(this.video.videoWidth * scale), height = Math.round(this.video.videoHeight * scale);
    Object.assign(this.grab, { width, height });
    Object.assign(this.canvas, { width, height });
    const f = settings.fx || 1.2 * width;
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/v1/streams`;
    this.ws = new WebSocket(url);
    this.ws.binaryType = "arraybuffer";
    this.began = performance.now();
    return new Promise((resolve, reject) => {
      this.ws.onopen = () => {
        this.ws.send(JSON.stringify({ type: "auth", key: apiKey() }));
        this.ws.send(JSON.stringify({ type: "start", model_version: settings.modelVersion, preset: settings.preset, save: settings.save,
          name: settings.name, queue_size: settings.queueSize, options: settings.options,
          intrinsics: { fx: f, fy: f, cx: width / 2, cy: height / 2, width, height } }));
      };
      this.ws.onmessage = (event) => {
        const message = JSON.parse(event.data);
        if (message.type === "started") {
          this.started = message;
          resolve(message);
          this.pump();
        } else if (!this.started) {
          reject(new Error(`${message.code}: ${message.reason}`));
        } else {
          this.receive(message);
        }
      };
      this.ws.onerror = () => reject(new Error("the WebSocket connection failed"));
      this.ws.onclose = () => { this.closed = true; };
    });
  }

  // Send the current video frame whenever the window has room; stop at the end of a file.
  async pump() {
    while (!this.closed && !this.ending) {
      if (this.video.ended) { this.end(); return; }
      if (this.inFlight.size >= this.started.queue_size || this.video.readyState < 2) {
        await new Promise((r) => setTimeout(r, 5));
        continue;
      }
      const ctx = this.grab.getContext("2d");
      ctx.drawImage(this.video, 0, 0, this.grab.width, this.grab.height);
      const bitmap = await createImageBitmap(this.grab);
      const jpeg = await new Promise((r) => this.grab.toBlob(r, "image/jpeg", 0.85)).then((b) => b.arrayBuffer());
      const frame = this.frame++;
      this.inFlight.set(frame, { sent: performance.now(), bitmap });
      this.ws.send(frameMessage(frame, this.video.currentTime, jpeg));
      await new Promise((r) => requestAnimationFrame(r));
    }
  }

  settle(frame) {
    const entry = this.inFlight.get(frame);
    this.inFlight.delete(frame);
    return entry;
  }

  receive(message) {
    if (message.type === "tracks") {
      const entry = this.settle(message.frame);
      if (!entry) return;
      this.counts.tracks += 1;
      this.latencies.push(performance.now() - entry.sent);
      if (this.latencies.length > 300) this.latencies.shift();
      this.draw(entry.bitmap, message.tracks);
      entry.bitmap.close();
      this.last = message;
    } else if (message.type === "dropped") {
      for (const frame of message.frames) this.settle(frame)?.bitmap.close();
      this.counts.dropped += message.frames.length;
      this.onLog(`dropped frames ${message.frames.join(", ")} (${message.reason}, ${message.policy})`);
    } else if (message.type === "error") {
      if (message.frame != null) this.settle(message.frame)?.bitmap.close();
      this.counts.errors += 1;
      this.onLog(`error ${message.code}: ${message.reason}`);
    } else if (message.type === "ended") {
      this.ended = message;
      this.ws.close();
    }
    this.onStats(this);
  }

  draw(bitmap, tracks) {
    const ctx = this.canvas.getContext("2d");
    ctx.drawImage(bitmap, 0, 0);
    ctx.lineWidth = 2;
    ctx.font = "12px system-ui";
    for (const t of tracks) {
      const [x1, y1, x2, y2] = t.box;
      const color = trackColor(t.id);
      ctx.strokeStyle = css(color);
      ctx.strokeRect(x1, y1, x2 - x1, y2 - y1);
      const depth = t.center_cam ? ` ${t.center_cam[2].toFixed(1)} m` : "";
      ctx.fillStyle = css(color, 0.85);
      ctx.fillRect(x1, y1 - 15, ctx.measureText(`${t.id}${depth}`).width + 8, 15);
      ctx.fillStyle = "#fff";
      ctx.fillText(`${t.id}${depth}`, x1 + 4, y1 - 3);
    }
  }

  end() {
    if (this.ending || this.closed) return;
    this.ending = true;
    this.ws.send(JSON.stringify({ type: "end" }));
  }

  stats() {
    const seconds = (performance.now() - this.began) / 1000;
    return { frames: this.counts.tracks, fps: this.counts.tracks / seconds, p50: percentile(this.latencies, 50),
      p99: percentile(this.latencies, 99), dropped: this.counts.dropped, errors: this.counts.errors,
      processing: this.last?.processing_ms, queue: this.last?.queue_ms };
  }
}

function statTable(stats) {
  const cells = [["frames", stats.frames, "frames"], ["fps", stats.fps.toFixed(1), "fps"],
    ["latency p50 ms", stats.p50.toFixed(1), "p50"], ["latency p99 ms", stats.p99.toFixed(1), "p99"],
    ["model ms", stats.processing?.toFixed(1) ?? "—", "processing"], ["queue ms", stats.queue?.toFixed(1) ?? "—", "queue"],
    ["dropped", stats.dropped, "dropped"], ["errors", stats.errors, "errors"]];
  return el("table", { class: "data" }, el("tbody", {}, cells.map(([label, value, id]) =>
    el("tr", {}, el("th", {}, label), el("td", { class: "num", "data-testid": `stat-${id}` }, value)))));
}

shell("stream", async (main) => {
  const video = el("video", { muted: true, playsinline: true, style: "display:none" });
  const canvas = el("canvas", { "data-testid": "stream-canvas", style: "width:100%;background:#111" });
  const file = el("input", { type: "file", accept: "video/*", "data-testid": "video-file" });
  const model = el("select", { "data-testid": "model-version" });
  const preset = el("select", { "data-testid": "preset" });
  const alpha = el("input", { type: "number", step: 0.1, min: 0, max: 1, placeholder: "preset", style: "width:70px" });
  const high = el("input", { type: "number", step: 0.05, min: 0, max: 1, placeholder: "preset", "data-testid": "high-score",
    style: "width:70px" });
  const low = el("input", { type: "number", step: 0.05, min: 0, max: 1, placeholder: "preset", "data-testid": "low-score",
    style: "width:70px" });
  const queue = el("input", { type: "number", min: 1, max: 64, value: 2, style: "width:60px" });
  const maxWidth = el("input", { type: "number", min: 32, max: 4096, value: 960, "data-testid": "max-width",
    style: "width:80px" });
  const save = el("input", { type: "checkbox", "data-testid": "save-run" });
  const status = el("div", { class: "muted", "data-testid": "stream-status" }, readOnly()
    ? "This key is read-only: streaming takes a full key (the Team page makes one)." : "Choose a video file or the webcam.");
  const stats = el("div");
  const log = el("pre", { class: "mono", "data-testid": "stream-log", style: "max-height:160px;overflow:auto" });
  let live = null;

  const onLog = (line) => { log.textContent = `${line}\n${log.textContent}`.slice(0, 4000); };
  const onStats = (stream) => {
    stats.replaceChildren(statTable(stream.stats()));
    if (stream.ended) {
      const run = stream.ended.run_id;
      status.replaceChildren(`Ended: ${stream.ended.frames} frames, ${stream.ended.dropped} dropped. `,
        run != null ? el("a", { href: `/web/run.html?id=${run}`, "data-testid": "run-link" }, `Saved as run ${run}`) : "");
    }
  };

  // The tracker presets the protocol accepts, its default chosen.
  async function listPresets() {
    const schema = (await api("/v1/streams/protocol")).messages.start.properties.preset;
    preset.replaceChildren(...schema.enum.map((name) => el("option", { value: name }, name)));
    preset.value = schema.default;
    preset.title = schema.description;
  }

  // The team's models, newest first (or the one the address names, `?model=N`).
  async function listModels() {
    const models = await teamModels();
    model.replaceChildren(...(models.length
      ? models.map((m) => el("option", { value: m.id }, `${m.id} · ${m.name} (${new Date(m.created_at).toLocaleDateString()})`))
      : [el("option", { value: "" }, "no model yet: train or upload one")]));
    if (param("model")) model.value = param("model");
  }

  async function go(source) {
    if (live) live.end();
    if (!model.value) { status.textContent = "Choose the model version to track with (the team has none yet)."; return; }
    if (source instanceof File) { video.srcObject = null; video.src = URL.createObjectURL(source); }
    else { video.src = ""; video.srcObject = source; }
    await video.play();
    const options = {};
    if (alpha.value) options.alpha = Number(alpha.value);
    if (high.value) options.high_score = Number(high.value);
    if (low.value) options.low_score = Number(low.value);
    live = new LiveStream(video, canvas, onStats, onLog);
    try {
      const started = await live.start({ modelVersion: Number(model.value), preset: preset.value, save: save.checked, options,
        queueSize: Number(queue.value) || 2, maxWidth: Number(maxWidth.value) || 960, name: source instanceof File ? source.name : "webcam" });
      status.textContent = `Streaming (stream ${started.stream_id.slice(0, 8)}, queue ${started.queue_size}, ${started.drop_policy}).`;
    } catch (error) {
      status.replaceChildren(el("div", { class: "error", "data-testid": "error" }, error.message));
    }
  }

  file.addEventListener("change", () => file.files[0] && go(file.files[0]));
  const webcam = el("button", { "data-testid": "webcam", onclick: async () => {
    try { go(await navigator.mediaDevices.getUserMedia({ video: true, audio: false })); }
    catch (error) { status.textContent = `No webcam: ${error.message}`; }
  } }, "Use webcam");
  const stop = el("button", { class: "secondary", "data-testid": "stop", onclick: () => live?.end() }, "Stop");

  try { await Promise.all([listModels(), listPresets()]); }
  catch (error) { status.replaceChildren(el("div", { class: "error", "data-testid": "error" }, error.message)); }
  main.replaceChildren(el("h1", {}, "Live stream"),
    el("div", { class: "panel row writes" },
      el("label", {}, "Model version ", model), el("label", {}, "preset ", preset), el("label", {}, "alpha ", alpha), el("label", {}, "high score ", high),
      el("label", {}, "low score ", low),
      el("label", {}, "queue ", queue), el("label", {}, "max width ", maxWidth), el("label", {}, save, " save as run"), file, webcam, stop),
    el("div", { class: "row" }, el("div", { class: "panel grow" }, canvas, status),
      el("div", { class: "panel", style: "min-width:260px" }, stats, log)),
    video);
});
