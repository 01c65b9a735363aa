// The drive page: keys, gamepad and an on-screen joystick in; one control message (also the
// heartbeat) every 100 ms over the websocket; frames and state out of it. The server decides
// what the robot does (the mux); this page only says what the human asks for.
"use strict";

const HEARTBEAT_MS = 100;
const STEP = 0.1; // one i/k/j/l press changes throttle or steering by this much
const DEADZONE = 0.08; // gamepad stick deadzone

const input = { steering: 0, throttle: 0, brake: false };
let pendingActions = [];
let pendingMaxThrottle = null;
let ws = null;
let joystickActive = false;
let lastState = null;
const urls = { C: null, T: null };

const $ = (id) => document.getElementById(id);
const clamp = (v) => Math.max(-1, Math.min(1, v));

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${scheme}://${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { $("link").textContent = "connected"; $("link").className = "good"; };
  ws.onclose = () => {
    $("link").textContent = "disconnected: the robot stopped; reconnecting…";
    $("link").className = "bad";
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const msg = JSON.parse(ev.data);
      if (msg.type === "state") showState(msg);
      else if (msg.type === "error") $("error").textContent = msg.message;
      return;
    }
    const bytes = new Uint8Array(ev.data);
    const tag = String.fromCharCode(bytes[0]);
    const img = tag === "C" ? $("camera") : tag === "T" ? $("topdown") : null;
    if (!img) return;
    const url = URL.createObjectURL(new Blob([bytes.subarray(1)], { type: "image/jpeg" }));
    img.onload = () => { if (urls[tag] && urls[tag] !== url) URL.revokeObjectURL(urls[tag]); urls[tag] = url; };
    img.src = url;
    if (tag === "C") img.dataset.frames = String(Number(img.dataset.frames || 0) + 1);
  };
}

function send() {
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  const msg = { steering: input.steering, throttle: input.throttle, brake: input.brake };
  if (pendingActions.length) msg.actions = pendingActions;
  if (pendingMaxThrottle !== null) msg.max_throttle = pendingMaxThrottle;
  ws.send(JSON.stringify(msg));
  pendingActions = [];
  pendingMaxThrottle = null;
}

function act(action) { pendingActions.push(action); send(); }

function pollGamepad() {
  if (!navigator.getGamepads || joystickActive) return;
  const pad = [...navigator.getGamepads()].find((p) => p && p.connected);
  $("gamepad").textContent = pad ? `gamepad: ${pad.id}` : "";
  if (!pad) return;
  const dz = (v) => (Math.abs(v) < DEADZONE ? 0 : v);
  // Left stick: x right is +1, y down is +1; the robot's steering > 0 turns left.
  input.steering = clamp(-dz(pad.axes[0] || 0));
  input.throttle = clamp(-dz(pad.axes[1] || 0));
  input.brake = Boolean(pad.buttons[0] && pad.buttons[0].pressed);
}

document.addEventListener("keydown", (ev) => {
  if (ev.target && ev.target.tagName === "INPUT") return;
  const k = ev.key.toLowerCase();
  if (k === "i") input.throttle = clamp(input.throttle + STEP);
  else if (k === "k") input.throttle = clamp(input.throttle - STEP);
  else if (k === "j") input.steering = clamp(input.steering + STEP);
  else if (k === "l") input.steering = clamp(input.steering - STEP);
  else if (k === " ") { input.brake = true; input.throttle = 0; }
  else if (k === "r" && !ev.repeat) act("record_toggle");
  else return;
  ev.preventDefault();
  input.throttle = Math.round(input.throttle * 100) / 100;
  input.steering = Math.round(input.steering * 100) / 100;
  send();
});
document.addEventListener("keyup", (ev) => {
  if (ev.key === " ") { input.brake = false; send(); }
});

function setupJoystick() {
  const pad = $("joystick");
  const knob = $("knob");
  const move = (ev) => {
    const r = pad.getBoundingClientRect();
    const half = r.width / 2;
    let x = (ev.clientX - r.left - half) / half;
    let y = (ev.clientY - r.top - half) / half;
    const n = Math.hypot(x, y);
    if (n > 1) { x /= n; y /= n; }
    knob.style.left = `${half + x * half - 25}px`;
    knob.style.top = `${half + y * half - 25}px`;
    input.steering = clamp(-x);
    input.throttle = clamp(-y);
    send();
  };
  const release = () => {
    joystickActive = false;
    knob.style.left = "65px"; knob.style.top = "65px";
    input.steering = 0; input.throttle = 0;
    send();
  };
  pad.addEventListener("pointerdown", (ev) => { joystickActive = true; pad.setPointerCapture(ev.pointerId); move(ev); });
  pad.addEventListener("pointermove", (ev) => { if (joystickActive) move(ev); });
  pad.addEventListener("pointerup", release);
  pad.addEventListener("pointercancel", release);
}

function setupButtons() {
  for (const b of document.querySelectorAll("#modes button")) {
    b.addEventListener("click", () => act(`mode_${b.dataset.mode}`));
  }
  $("record").addEventListener("click", () => act("record_toggle"));
  $("new-session").addEventListener("click", () => act("new_session"));
  $("estop").addEventListener("click", () => {
    act(lastState && lastState.estop ? "estop_release" : "estop");
  });
  const slider = $("max-throttle");
  slider.addEventListener("input", () => {
    pendingMaxThrottle = Number(slider.value);
    $("max-throttle-value").textContent = Number(slider.value).toFixed(2);
    send();
  });
}

const fmt = (v, digits = 2) => (v === null || v === undefined ? "–" : Number(v).toFixed(digits));

function showState(st) {
  lastState = st;
  $("source").textContent = st.source + (st.driving ? "" : " (another page is driving: watching)");
  $("st-mode").textContent = st.mode;
  $("st-speed").textContent = st.speed_m_s === null ? "–" : `${fmt(st.speed_m_s)} m/s`;
  $("st-command").textContent = `steering ${fmt(st.steering)} throttle ${fmt(st.throttle)}`;
  $("st-input").textContent = `steering ${fmt(input.steering)} throttle ${fmt(input.throttle)}${input.brake ? " brake" : ""}`;
  $("st-reason").textContent = st.stop_reason || "driving";
  $("st-reason").className = st.stop_reason ? "bad" : "good";
  $("st-recording").textContent = st.recording_enabled ? (st.recording ? "on" : "off") : "off (no --record-dir)";
  $("st-session").textContent = st.session || "–";
  let frames = String(st.frames_recorded);
  if (st.auto_record_throttle !== null && st.auto_record_throttle !== undefined) {
    frames += ` (${st.frames_skipped_throttle} left out at |throttle| ≤ ${st.auto_record_throttle})`;
  }
  $("st-frames").textContent = frames;
  const p = st.pilot_output;
  $("st-pilot").textContent = !st.pilot ? "none" : p ? `steering ${fmt(p.steering)} throttle ${fmt(p.throttle)} ${fmt(p.latency_ms, 1)} ms${p.valid ? "" : " INVALID"}` : "idle (user mode)";
  $("record").classList.toggle("recording", Boolean(st.recording));
  $("record").disabled = !st.recording_enabled;
  $("record").title = st.recording_enabled ? "" : "start edgedrive drive with --record-dir DIR to record";
  $("new-session").disabled = !st.recording_enabled;
  $("estop").textContent = st.estop ? "release E-stop" : "E-stop";
  for (const b of document.querySelectorAll("#modes button")) {
    const why = st.pilot_modes_disabled[b.dataset.mode];
    b.disabled = Boolean(why);
    b.title = why || "";
    b.classList.toggle("active", st.mode === b.dataset.mode);
  }
  const slider = $("max-throttle");
  slider.max = st.throttle_cap;  // the --max-throttle limit: the slider only lowers it
  if (document.activeElement !== slider && pendingMaxThrottle === null) {
    slider.value = st.max_throttle;
    $("max-throttle-value").textContent = fmt(st.max_throttle);
  }
  $("events").replaceChildren(...st.events.map((e) => { const li = document.createElement("li"); li.textContent = e; return li; }));
  if (st.last_error) $("error").textContent = st.last_error;
}

setupButtons();
setupJoystick();
connect();
setInterval(() => { pollGamepad(); send(); }, HEARTBEAT_MS);
