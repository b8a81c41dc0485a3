// arcball-hid.js: a browser client of the arcball-hid daemon's WebSocket
// (docs/protocol.md: the socket protocol, one JSON message a WebSocket text message).
//
//   import { ArcballClient } from "./arcball-hid.js";
//   const client = new ArcballClient("ws://127.0.0.1:8765/ws", {
//     rate: 60,                                   // subscribe options (devices, rate)
//     onorientation(q, arc, axis, device, msg) { ... },
//   });
//   client.connect();
//
// It connects, subscribes (again after every reconnect), calls onorientation
// for every orientation message, and reconnects with exponential backoff when
// the connection drops. send(cmd) returns a promise of the reply (matched by
// id). No dependencies; an ES module.

const BACKOFF_MIN_MS = 250;
const BACKOFF_MAX_MS = 5000;

export class ArcballClient {
  constructor(url, options = {}) {
    this.url = url;
    this.devices = options.devices ?? null;  // null: every device
    this.rate = options.rate ?? null;        // null: every update
    this.onorientation = options.onorientation ?? null;
    this.onhello = options.onhello ?? null;
    this.onopen = options.onopen ?? null;
    this.onclose = options.onclose ?? null;
    this.onerror = options.onerror ?? null;  // error replies with no pending request
    this.ws = null;
    this.hello = null;
    this.connected = false;
    this.closed = false;
    this._backoff = BACKOFF_MIN_MS;
    this._timer = null;
    this._nextId = 1;
    this._pending = new Map();  // id -> {resolve, reject}
  }

  connect() {
    this.closed = false;
    if (this._timer !== null) { clearTimeout(this._timer); this._timer = null; }
    const ws = new WebSocket(this.url);
    this.ws = ws;
    ws.onopen = () => { this._backoff = BACKOFF_MIN_MS; };
    ws.onmessage = (event) => this._receive(event.data);
    ws.onclose = () => this._lost(ws);
    // An error is followed by close, which does the reconnecting.
    ws.onerror = () => {};
    return this;
  }

  close() {
    this.closed = true;
    if (this._timer !== null) { clearTimeout(this._timer); this._timer = null; }
    if (this.ws) this.ws.close();
  }

  // Send a command; resolves with its reply (an "error" reply rejects).
  send(cmd) {
    if (!this.ws || this.ws.readyState !== WebSocket.OPEN) {
      return Promise.reject(new Error("not connected"));
    }
    const id = this._nextId++;
    const message = { ...cmd, id };
    return new Promise((resolve, reject) => {
      this._pending.set(id, { resolve, reject });
      this.ws.send(JSON.stringify(message));
    });
  }

  // Send without waiting for the reply (the page's drags: many a second).
  post(cmd) {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(cmd));
  }

  subscribe(devices = this.devices, rate = this.rate) {
    this.devices = devices;
    this.rate = rate;
    const cmd = { cmd: "subscribe" };
    if (devices) cmd.devices = devices;
    if (rate) cmd.rate = rate;
    return this.send(cmd);
  }

  get(device) { return this.send(device ? { cmd: "get", device } : { cmd: "get" }); }
  status() { return this.send({ cmd: "status" }); }

  // One pointer event for a web: device: x, y in ball radii (x right, y up);
  // phase "begin" | "move" | "end" | "hover"; buttons: bit mask of modifiers.
  drag(phase, x, y, buttons = 0, device = undefined) {
    const cmd = { cmd: "drag", phase, x, y, buttons };
    if (device) cmd.device = device;
    this.post(cmd);
  }

  _receive(text) {
    let msg;
    try { msg = JSON.parse(text); } catch { return; }
    if (msg === null || typeof msg !== "object") return;
    if (msg.type === "hello") {
      this.hello = msg;
      this.connected = true;
      if (this.onhello) this.onhello(msg);
      this.subscribe().catch(() => {});
      if (this.onopen) this.onopen(msg);
      return;
    }
    if (msg.type === "orientation" && msg.id === undefined) {
      if (this.onorientation) this.onorientation(msg.q, msg.arc, msg.axis, msg.device, msg);
      return;
    }
    const waiter = msg.id !== undefined ? this._pending.get(msg.id) : undefined;
    if (waiter) {
      this._pending.delete(msg.id);
      if (msg.type === "error") waiter.reject(Object.assign(new Error(msg.message), { code: msg.error, reply: msg }));
      else waiter.resolve(msg);
    } else if (msg.type === "error" && this.onerror) {
      this.onerror(msg);
    }
  }

  _lost(ws) {
    if (ws !== this.ws) return;
    const was = this.connected;
    this.connected = false;
    for (const { reject } of this._pending.values()) reject(new Error("connection lost"));
    this._pending.clear();
    if (was && this.onclose) this.onclose();
    if (this.closed) return;
    const delay = this._backoff;
    this._backoff = Math.min(this._backoff * 2, BACKOFF_MAX_MS);
    this._timer = setTimeout(() => { this._timer = null; this.connect(); }, delay);
  }
}

// The daemon's WebSocket URL for a page served by the daemon itself.
export function defaultUrl(loc = window.location) {
  return `${loc.protocol === "https:" ? "wss:" : "ws:"}//${loc.host}/ws`;
}
