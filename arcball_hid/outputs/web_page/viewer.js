// The viewer page: a shaded object that turns with the device, and over it
// Shoemake's feedback (Graphics Interface 1992): the silhouette circle, the
// rubber-band arc of a drag, the constraint arcs of the armed axis set with
// the nearest one highlighted (only the chosen one during a constrained drag),
// and the orientation graphed as an arc.
//
// Rules of this page:
// * Messages only replace the newest state per device; each animation frame
//   draws that state once. A 1 kHz stream therefore costs a JSON parse per
//   message and never queues frames: the page is at most one frame behind.
// * Every point comes from the message (ball points, view frame: x right,
//   y up, z toward the viewer); the page computes only how to draw them.
// * Drags on the page go to the daemon's web device as "drag" commands, at
//   most one move per animation frame; the object then turns the way the
//   daemon says, never on its own.
// * window.arcballView is the page's state, for tests and benchmarks.

import * as THREE from "./three.module.min.js";
import { ArcballClient, defaultUrl } from "./arcball-hid.js";

const COLORS = {
  silhouette: "#8a8f98",
  rubber: "#ff7a00",      // the drag's rubber-band arc
  constraint: "#4a90e2",  // arcs of the armed axis set
  nearest: "#ffd400",     // the arc a drag would take / the chosen one
  orientation: "#c040ff", // orientation graphing
};
const RADIUS_FRACTION = 0.38;  // of the shorter side of the window
const STAMPS = 8192;           // ring buffers kept for benchmarks

const params = new URLSearchParams(window.location.search);
const stage = document.getElementById("stage");
const glCanvas = document.getElementById("gl");
const overlay = document.getElementById("overlay");
const ctx = overlay.getContext("2d");

// ---------------------------------------------------------------- sphere math

function quatRotate(q, v) {
  const [w, x, y, z] = q;
  const [vx, vy, vz] = v;
  const tx = 2 * (y * vz - z * vy), ty = 2 * (z * vx - x * vz), tz = 2 * (x * vy - y * vx);
  return [vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx)];
}

function normalize(v) {
  const n = Math.hypot(v[0], v[1], v[2]);
  return n > 0 ? [v[0] / n, v[1] / n, v[2] / n] : [0, 0, 1];
}

// n + 1 points along the great arc from p0 to p1 (spherical interpolation).
function arcPoints(p0, p1, n) {
  const dot = Math.max(-1, Math.min(1, p0[0] * p1[0] + p0[1] * p1[1] + p0[2] * p1[2]));
  const omega = Math.acos(dot);
  const s = Math.sin(omega);
  const pts = [];
  for (let k = 0; k <= n; k++) {
    const t = k / n;
    if (s < 1e-9) { pts.push(p0); continue; }
    const a = Math.sin((1 - t) * omega) / s, b = Math.sin(t * omega) / s;
    pts.push([a * p0[0] + b * p1[0], a * p0[1] + b * p1[1], a * p0[2] + b * p1[2]]);
  }
  return pts;
}

// The front half of the great circle perpendicular to axis (arcball.constraint_arc).
function constraintArc(axis, n = 32) {
  const [x, y, z] = normalize(axis);
  const s = Math.sqrt(Math.max(0, 1 - z * z));
  if (s < 1e-6) {
    const pts = [];
    for (let k = 0; k <= 4 * n; k++) {
      const a = (k / (4 * n)) * 2 * Math.PI;
      pts.push([Math.cos(a), Math.sin(a), 0]);
    }
    return pts;
  }
  const top = [-x * z / s, -y * z / s, s];
  const end = [y / s, -x / s, 0];
  const start = [-end[0], -end[1], 0];
  return arcPoints(start, top, n).slice(0, -1).concat(arcPoints(top, end, n));
}

// Orientation graphing (arcball.quat_to_ball_points): p0 on the rim, p1 = q p0.
function quatToBallPoints(q) {
  const [w, x, y, z] = q;
  const m = Math.max(Math.abs(x), Math.abs(y));
  let p0;
  if (m === 0) p0 = [0, 1, 0];
  else {
    const ux = x / m, uy = y / m, s = Math.hypot(ux, uy);
    p0 = [-uy / s, ux / s, 0];
  }
  const p1 = [w * p0[0] - z * p0[1], w * p0[1] + z * p0[0], x * p0[1] - y * p0[0]];
  return [p0, p1];
}

// ---------------------------------------------------------------- the 3-D object

const renderer = new THREE.WebGLRenderer({ canvas: glCanvas, antialias: true, preserveDrawingBuffer: true });
renderer.setClearColor(0x1b1e24, 1);
const scene = new THREE.Scene();
const camera = new THREE.OrthographicCamera(-1, 1, 1, -1, -10, 10);
camera.position.set(0, 0, 5);
scene.add(new THREE.AmbientLight(0xffffff, 0.45));
const light = new THREE.DirectionalLight(0xffffff, 1.6);
light.position.set(0.6, 0.9, 2.0);
scene.add(light);

// A die-like block with a distinct colour per face, so every turn shows.
const faceColors = [0x2f8f83, 0x236b62, 0x7a8391, 0x5a626e, 0xb9c1cc, 0x969ea9];
const block = new THREE.Mesh(
  new THREE.BoxGeometry(1.0, 0.8, 0.6),
  faceColors.map((color) => new THREE.MeshLambertMaterial({ color })),
);
const nose = new THREE.Mesh(new THREE.ConeGeometry(0.16, 0.35, 24), new THREE.MeshLambertMaterial({ color: 0xdfe5ec }));
nose.rotation.x = Math.PI / 2;
nose.position.z = 0.45;
const object = new THREE.Group();
object.add(block, nose);
scene.add(object);

// ---------------------------------------------------------------- state

const view = {
  connected: false,
  devices: [],            // names, from hello/status
  status: null,           // the last status reply
  selected: params.get("device") || null,
  webDevice: null,        // the daemon's web: device (drags go there)
  latest: new Map(),      // device -> newest message (with _recv, the page's time of receipt)
  applied: null,          // the message drawn on the last frame
  q: [1, 0, 0, 0],        // the object's orientation now (read back from three.js)
  frames: 0,
  received: [],           // [seq, device time t, receipt time] ring, for benchmarks
  appliedStamps: [],      // [seq, receipt time, frame time] ring, for benchmarks
  geometry: { cx: 0, cy: 0, r: 1, width: 0, height: 0 },
  colors: COLORS,
  client: null,
  now: () => performance.now(),
};
window.arcballView = view;

function ring(list, item) {
  // Trimmed in halves, not one by one: a shift per message at 1 kHz would move the whole list.
  list.push(item);
  if (list.length >= 2 * STAMPS) list.splice(0, STAMPS);
}

const client = new ArcballClient(params.get("ws") || defaultUrl(), {
  onhello(hello) {
    view.connected = true;
    view.devices = hello.devices;
    if (!view.selected || !hello.devices.includes(view.selected)) view.selected = hello.devices[0] ?? null;
    refreshStatus();
  },
  onclose() { view.connected = false; drawHud(); },
  onorientation(q, arc, axis, device, msg) {
    msg._recv = performance.now();
    view.latest.set(device, msg);
    ring(view.received, [msg.seq, msg.t, msg._recv, device]);
  },
});
view.client = client;
client.connect();

async function refreshStatus() {
  if (!client.connected) return;
  try {
    const status = await client.status();
    view.status = status;
    view.devices = status.devices.map((d) => d.name);
    const web = status.devices.find((d) => typeof d.url === "string" && d.url.startsWith("web:"));
    view.webDevice = web ? web.name : null;
  } catch {
    return;  // reconnecting: the next hello refreshes
  }
  drawHud();
}
setInterval(refreshStatus, 1000);

// ---------------------------------------------------------------- the corner

const hudConn = document.getElementById("conn");
const hudDevices = document.getElementById("devices");
const picker = document.getElementById("picker");
picker.addEventListener("change", () => { view.selected = picker.value; view.applied = null; });

function losses(d) {
  const t = d.transport || {}, dec = d.decoder || {};
  return (t.lost || 0) + (t.corrupt || 0) + (dec.short || 0) + (dec.unknown_id || 0);
}

function drawHud() {
  hudConn.textContent = view.connected ? "connected" : "connecting…";
  hudConn.className = view.connected ? "" : "down";
  const devices = view.status ? view.status.devices : [];
  hudDevices.replaceChildren(...devices.map((d) => {
    const row = document.createElement("div");
    row.className = "dev";
    row.dataset.device = d.name;
    const state = document.createElement("span");
    state.className = d.state === "connected" ? "state-connected" : "state-other";
    state.textContent = d.state;
    row.append(`${d.name === view.selected ? "▸ " : ""}${d.name} `, state, ` · lost ${losses(d)}`);
    return row;
  }));
  picker.hidden = devices.length < 2;
  const names = devices.map((d) => d.name).join("\n");
  if (picker.dataset.names !== names) {
    picker.dataset.names = names;
    picker.replaceChildren(...devices.map((d) => new Option(d.name, d.name)));
  }
  if (view.selected) picker.value = view.selected;
}

// ---------------------------------------------------------------- drawing

function resize() {
  const width = stage.clientWidth, height = stage.clientHeight;
  const dpr = window.devicePixelRatio || 1;
  const r = RADIUS_FRACTION * Math.min(width, height);
  view.geometry = { cx: width / 2, cy: height / 2, r, width, height };
  renderer.setPixelRatio(dpr);
  renderer.setSize(width, height, false);
  overlay.width = Math.round(width * dpr);
  overlay.height = Math.round(height * dpr);
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  // One world unit is one ball radius; the ball's centre is the window's.
  camera.left = -width / 2 / r; camera.right = width / 2 / r;
  camera.top = height / 2 / r; camera.bottom = -height / 2 / r;
  camera.updateProjectionMatrix();
  view.dirty = true;
}
window.addEventListener("resize", resize);
resize();

function screen(p) {
  const { cx, cy, r } = view.geometry;
  return [cx + p[0] * r, cy - p[1] * r];
}

function strokePath(points, color, width, dashBack = false) {
  // Points behind the ball (z < 0) are drawn dashed: the arc goes round the back.
  ctx.strokeStyle = color;
  ctx.lineWidth = width;
  ctx.lineCap = "round";
  for (const back of dashBack ? [false, true] : [false]) {
    ctx.setLineDash(back ? [4, 5] : []);
    ctx.beginPath();
    let pen = false;
    for (const p of points) {
      const visible = dashBack ? (p[2] < 0) === back : true;
      const [x, y] = screen(p);
      if (visible && pen) ctx.lineTo(x, y);
      else if (visible) { ctx.moveTo(x, y); pen = true; }
      else pen = false;
    }
    ctx.stroke();
  }
  ctx.setLineDash([]);
}

function dot(p, color, size) {
  const [x, y] = screen(p);
  ctx.fillStyle = color;
  ctx.beginPath();
  ctx.arc(x, y, size, 0, 2 * Math.PI);
  ctx.fill();
}

function sameAxis(a, b) {
  return a && b && Math.abs(a[0] - b[0]) < 1e-9 && Math.abs(a[1] - b[1]) < 1e-9 && Math.abs(a[2] - b[2]) < 1e-9;
}

function drawOverlay(msg) {
  const { width, height } = view.geometry;
  ctx.clearRect(0, 0, width, height);
  strokePath(constraintArc([0, 0, 1], 64), COLORS.silhouette, 2);  // the silhouette circle
  if (!msg) return;
  // Orientation graphing: the arc whose drag gives q.
  const [o0, o1] = quatToBallPoints(msg.q);
  strokePath(arcPoints(o0, o1, 64), COLORS.orientation, 2, true);
  dot(o0, COLORS.orientation, 3);
  // Constraint arcs: the armed set with the nearest highlighted; during a
  // constrained drag only the chosen one.
  if (msg.dragging && msg.axis) {
    strokePath(constraintArc(msg.axis), COLORS.nearest, 4);
  } else if (msg.axes) {
    for (const a of msg.axes) if (!sameAxis(a, msg.hover)) strokePath(constraintArc(a), COLORS.constraint, 3);
    if (msg.hover) strokePath(constraintArc(msg.hover), COLORS.nearest, 4);
  }
  // The rubber band: a great arc from where the drag began to where it is.
  if (msg.arc) {
    const [p0, p1] = msg.arc;
    strokePath(arcPoints(p0, p1, 48), COLORS.rubber, 4);
    dot(p0, COLORS.rubber, 5);
    dot(p1, COLORS.rubber, 5);
  }
}

function frame(now) {
  view.frames += 1;
  const msg = view.selected ? view.latest.get(view.selected) : undefined;
  if (msg !== undefined && msg !== view.applied) {
    const [w, x, y, z] = msg.q;
    object.quaternion.set(x, y, z, w);  // three.js stores x, y, z, w
    view.applied = msg;
    ring(view.appliedStamps, [msg.seq, msg._recv, now, performance.now()]);
    view.dirty = true;
  }
  if (view.dirty) {
    view.dirty = false;
    const oq = object.quaternion;
    view.q = [oq.w, oq.x, oq.y, oq.z];
    renderer.render(scene, camera);
    drawOverlay(view.applied);
    view.drawnSeq = view.applied ? view.applied.seq : 0;
  }
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);

// ---------------------------------------------------------------- the page as input

let dragging = false;
let pendingMove = null;

function ballXY(event) {
  const rect = stage.getBoundingClientRect();
  const { cx, cy, r } = view.geometry;
  return [(event.clientX - rect.left - cx) / r, (cy - (event.clientY - rect.top)) / r];
}

function modifiers(event) {
  return (event.shiftKey ? 2 : 0) | (event.ctrlKey || event.altKey ? 4 : 0);
}

function target() {
  return view.webDevice || undefined;
}

stage.addEventListener("pointerdown", (event) => {
  if (event.button !== 0 || !view.webDevice) return;
  stage.setPointerCapture(event.pointerId);
  dragging = true;
  stage.classList.add("dragging");
  if (view.selected !== view.webDevice) { view.selected = view.webDevice; drawHud(); }
  const [x, y] = ballXY(event);
  client.drag("begin", x, y, modifiers(event), target());
  event.preventDefault();
});

stage.addEventListener("pointermove", (event) => {
  if (!view.webDevice) return;
  const [x, y] = ballXY(event);
  const phase = dragging ? "move" : "hover";
  // Coalesced to one per animation frame: the daemon needs no more than the page draws.
  if (pendingMove === null) requestAnimationFrame(sendMove);
  pendingMove = [phase, x, y, modifiers(event)];
});

function sendMove() {
  const move = pendingMove;
  pendingMove = null;
  if (move !== null && (move[0] === "move") === dragging) client.drag(move[0], move[1], move[2], move[3], target());
}

function release(event) {
  if (!dragging) return;
  dragging = false;
  stage.classList.remove("dragging");
  if (pendingMove !== null && pendingMove[0] === "move") sendMove();
  const [x, y] = ballXY(event);
  client.drag("end", x, y, modifiers(event), target());
}
stage.addEventListener("pointerup", release);
stage.addEventListener("pointercancel", release);

// A modifier pressed or let go while hovering arms or disarms the constraint now.
let lastHover = null;
stage.addEventListener("pointermove", (event) => { lastHover = ballXY(event); });
for (const type of ["keydown", "keyup"]) {
  window.addEventListener(type, (event) => {
    if (dragging || lastHover === null || !view.webDevice) return;
    if (!["Shift", "Control", "Alt"].includes(event.key)) return;
    client.drag("hover", lastHover[0], lastHover[1], modifiers(event), target());
  });
}
