// The HMD page: the remote site through the robot head's two eyes, rendered here with
// three.js (the user's GPU), side by side for a cardboard viewer.
//
// GET /api/sessions/{id}/scene gives the remote scene's geoms (MuJoCo sizes and poses in
// their bodies); the session stream with ?head=only sends `head` messages: the head state
// (eye poses in the slave's shoulder frame: x forward, y left, z up [m]) and every body's
// world pose. Each eye is a three.js camera put exactly at its MuJoCo camera's pose (both
// look along their -z with +y up). The operator's head turns the robot head: phone
// DeviceOrientation, mouse drag, or a WebXR headset; inputs go back on the same stream as
// {"head": {"yaw", "pitch", "seq"}} (yaw positive left, pitch positive down [rad]).
import * as THREE from "../vendor/three/three.module.js";

const params = new URLSearchParams(location.search);
const sessionId = params.get("session") || "default";
const api = `/api/sessions/${encodeURIComponent(sessionId)}`;
const SEND_INTERVAL_MS = 1000 / 60; // at most one head input per display frame
const DRAG_RAD_PER_PX = THREE.MathUtils.degToRad(0.25);
const PITCH_LIMIT = Math.PI / 2 - 0.01;

// Test and debugging hooks (tests/browser/test_browser_hmd.py, benchmarks/head.py).
const hmd = (window.__hmd = {
  ready: false,
  frames: 0,
  messages: 0, // stream messages received
  log: [], // per rendered frame: {t, seq, q, received}
  head: null, // the last head message's head state
  look: { yaw: 0, pitch: 0 }, // the operator's head (what we send)
  seq: 0,
  sentAt: new Map(), // seq -> performance.now() when sent
  latencyMs: null,
  renderMs: null, // the last frame's draw time
  scale: 1, // resolution scale (adaptive unless ?scale=)
  source: "mouse",
});

const $ = (id) => document.getElementById(id);
const canvas = $("eyes");
$("session-name").textContent = `session ${sessionId}`;
$("console-link").href = "/";

function message(text) {
  $("message").textContent = text || "";
}

// -- the scene --------------------------------------------------------------------------------
// Antialiasing (?aa=1) costs a lot on software WebGL, and latency matters more here.
const renderer = new THREE.WebGLRenderer({ canvas, antialias: params.get("aa") === "1" });
// Resolution: ?scale=S fixes the pixel ratio to S x devicePixelRatio; otherwise it adapts.
// A GPU that cannot fill both eyes at the display rate (software WebGL, a weak phone) queues
// frames, and every queued frame adds its time to the latency of the next: drawing fewer
// pixels keeps motion-to-photon short. The scale drops by 20 % while frames come slower than
// SLOW_FRAME_MS and recovers by 10 % while they come faster than FAST_FRAME_MS.
const DPR = Math.min(window.devicePixelRatio || 1, 2);
const FIXED_SCALE = Number(params.get("scale")) > 0 ? Math.min(1, Number(params.get("scale"))) : null;
const SLOW_FRAME_MS = 24;
const FAST_FRAME_MS = 18;
const MIN_SCALE = 0.25;
let scale = FIXED_SCALE ?? 1;
renderer.setPixelRatio(DPR * scale);
renderer.setScissorTest(true);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1b2430);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404850, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.4);
sun.position.set(0.5, 0.3, 2.0);
scene.add(sun);
const bodies = []; // body index -> THREE.Group, posed from the stream

function geometryOf(g) {
  const s = g.size;
  switch (g.type) {
    case "box":
      return new THREE.BoxGeometry(2 * s[0], 2 * s[1], 2 * s[2]);
    case "sphere":
      return new THREE.SphereGeometry(s[0], 20, 14);
    case "ellipsoid":
      return new THREE.SphereGeometry(1, 20, 14).scale(s[0], s[1], s[2]);
    case "capsule": // MuJoCo: along local z; three.js: along y
      return new THREE.CapsuleGeometry(s[0], 2 * s[1], 6, 16).rotateX(Math.PI / 2);
    case "cylinder":
      return new THREE.CylinderGeometry(s[0], s[0], 2 * s[1], 24).rotateX(Math.PI / 2);
    case "plane": {
      // MuJoCo's size 0 is an infinite plane: 40 m reaches the horizon from a standing head.
      const w = s[0] > 0 ? 2 * s[0] : 40;
      const h = s[1] > 0 ? 2 * s[1] : 40;
      return new THREE.PlaneGeometry(w, h);
    }
    default:
      return null;
  }
}

function buildScene(desc) {
  for (let b = 0; b < desc.bodies.length; b++) {
    const group = new THREE.Group();
    group.name = desc.bodies[b];
    group.matrixAutoUpdate = true;
    scene.add(group);
    bodies.push(group);
  }
  for (const g of desc.geoms) {
    const geometry = geometryOf(g);
    if (!geometry) continue;
    const [r, gr, b, a] = g.rgba;
    let mesh;
    if (g.type === "plane") {
      mesh = new THREE.Group();
      const floor = new THREE.Mesh(geometry, new THREE.MeshLambertMaterial({ color: 0x2c3e50 }));
      const grid = new THREE.GridHelper(geometry.parameters.width, geometry.parameters.width / 0.25, 0x8899aa, 0x51606e);
      grid.rotateX(Math.PI / 2); // GridHelper lies in x-z; the MuJoCo plane in x-y
      grid.position.z = 0.001;
      mesh.add(floor, grid);
    } else {
      const material = new THREE.MeshLambertMaterial({
        color: new THREE.Color(r, gr, b),
        transparent: a < 1,
        opacity: a,
      });
      mesh = new THREE.Mesh(geometry, material);
    }
    mesh.visible = a > 1e-3;
    mesh.position.fromArray(g.position);
    mesh.quaternion.set(g.wxyz[1], g.wxyz[2], g.wxyz[3], g.wxyz[0]);
    mesh.name = g.name;
    bodies[g.body].add(mesh);
  }
}

// -- the eyes ---------------------------------------------------------------------------------
const eyes = {
  left: new THREE.PerspectiveCamera(45, 1, 0.01, 40),
  right: new THREE.PerspectiveCamera(45, 1, 0.01, 40),
};

function poseCamera(camera, pose) {
  camera.position.fromArray(pose.position);
  const q = pose.wxyz;
  camera.quaternion.set(q[1], q[2], q[3], q[0]);
  camera.updateMatrixWorld(true);
}

function applyHead(msg) {
  const xpos = msg.bodies.xpos;
  const xquat = msg.bodies.xquat;
  for (let b = 1; b < bodies.length && b < xpos.length; b++) {
    bodies[b].position.fromArray(xpos[b]);
    const q = xquat[b];
    bodies[b].quaternion.set(q[1], q[2], q[3], q[0]);
  }
  const h = msg.head;
  for (const name of ["left", "right"]) {
    if (eyes[name].fov !== h.fovy) {
      eyes[name].fov = h.fovy;
      eyes[name].updateProjectionMatrix();
    }
    poseCamera(eyes[name], h[name]);
  }
}

function resize() {
  const w = window.innerWidth;
  const h = window.innerHeight;
  renderer.setSize(w, h, false);
  for (const cam of Object.values(eyes)) {
    cam.aspect = w / 2 / h;
    cam.updateProjectionMatrix();
  }
  dirty = true;
}
window.addEventListener("resize", resize);

let pending = null; // the newest head message not yet drawn
let pendingAt = 0;
let dirty = true; // redraw needed (resize) even without a new head message
let drewAt = null; // when the last draw ended, for the next frame's interval
let frameEma = 1000 / 60;
let adaptCount = 0;

function adapt(now) {
  // The interval from the end of one draw to the next animation frame: long if it waited.
  if (drewAt === null) return;
  frameEma += 0.2 * (now - drewAt - frameEma);
  drewAt = null;
  if (FIXED_SCALE !== null || ++adaptCount < 10) return;
  adaptCount = 0;
  let next = scale;
  if (frameEma > SLOW_FRAME_MS && scale > MIN_SCALE) next = Math.max(MIN_SCALE, scale * 0.8);
  else if (frameEma < FAST_FRAME_MS && scale < 1) next = Math.min(1, scale * 1.1);
  if (next !== scale) {
    scale = next;
    hmd.scale = scale;
    renderer.setPixelRatio(DPR * scale);
    resize();
  }
}

function render(now) {
  if (renderer.xr.isPresenting) return;
  requestAnimationFrame(render);
  adapt(now);
  // Draw only what is new: a frame that changes nothing would only delay the next one.
  if (!pending && !dirty) return;
  dirty = false;
  let drew = null;
  if (pending) {
    applyHead(pending);
    drew = pending;
    pending = null;
  }
  const start = performance.now();
  const size = renderer.getSize(new THREE.Vector2());
  const half = Math.floor(size.x / 2);
  for (const [i, cam] of [eyes.left, eyes.right].entries()) {
    renderer.setViewport(i * half, 0, half, size.y);
    renderer.setScissor(i * half, 0, half, size.y);
    renderer.render(scene, cam);
  }
  hmd.frames += 1;
  const t = performance.now();
  hmd.renderMs = t - start;
  drewAt = t;
  if (drew) {
    const h = drew.head;
    const sent = hmd.sentAt.get(h.seq);
    if (sent !== undefined) {
      hmd.latencyMs = t - sent;
      hmd.sentAt.delete(h.seq);
    }
    hmd.log.push({ t, seq: h.seq, q: h.q, received: pendingAt, tick: drew.tick, render: hmd.renderMs });
    if (hmd.log.length > 4000) hmd.log.splice(0, 1000);
    hud(drew);
  }
}

function deg(x) {
  return THREE.MathUtils.radToDeg(x).toFixed(1);
}

function hud(msg) {
  const h = msg.head;
  $("status").textContent = msg.status + (h.holding ? " (head held)" : "") + (h.clamped ? " · at a limit" : "");
  $("latency").textContent = hmd.latencyMs === null ? "–" : hmd.latencyMs.toFixed(0);
  $("tracking").textContent = h.error_deg.toFixed(2);
  $("pan").textContent = deg(h.q[0]);
  $("tilt").textContent = deg(h.q[1]);
  $("input").textContent = hmd.source;
}

// -- the stream -------------------------------------------------------------------------------
let ws = null;
let lastSend = -Infinity;
let sendTimer = null;

function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const client = `hmd-${Math.random().toString(16).slice(2, 8)}`;
  ws = new WebSocket(`${proto}://${location.host}${api}/stream?hz=60&head=only&client=${client}`);
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    hmd.messages += 1;
    if (msg.type === "head") {
      pending = msg;
      pendingAt = performance.now();
      hmd.head = msg.head;
      if (!hmd.ready) {
        hmd.look = { yaw: msg.head.target[0], pitch: msg.head.target[1] }; // drag from where it looks
        hmd.ready = true;
        document.body.dataset.ready = "1";
      }
    } else if (msg.type === "error") {
      message(`${msg.status}: ${typeof msg.detail === "string" ? msg.detail : JSON.stringify(msg.detail)}`);
    }
  };
  ws.onclose = (ev) => {
    $("status").textContent = `disconnected (${ev.code}) – retrying`;
    setTimeout(connect, 1000);
  };
}

function sendLook() {
  sendTimer = null;
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  const now = performance.now();
  hmd.seq += 1;
  hmd.sentAt.set(hmd.seq, now);
  if (hmd.sentAt.size > 600) hmd.sentAt.delete(hmd.sentAt.keys().next().value);
  lastSend = now;
  ws.send(JSON.stringify({ head: { yaw: hmd.look.yaw, pitch: hmd.look.pitch, seq: hmd.seq } }));
}

// The operator's head looks at (yaw, pitch) [rad]: send it now, or at the next send slot.
function look(yaw, pitch, source) {
  const wrapped = Math.atan2(Math.sin(yaw), Math.cos(yaw));
  hmd.look = { yaw: wrapped, pitch: Math.max(-PITCH_LIMIT, Math.min(PITCH_LIMIT, pitch)) };
  hmd.source = source;
  const wait = lastSend + SEND_INTERVAL_MS - performance.now();
  if (wait <= 0) sendLook();
  else if (sendTimer === null) sendTimer = setTimeout(sendLook, wait);
}
hmd.lookAt = look;

// -- inputs: mouse drag -------------------------------------------------------------------------
let drag = null;
canvas.addEventListener("pointerdown", (e) => {
  drag = { x: e.clientX, y: e.clientY, yaw: hmd.look.yaw, pitch: hmd.look.pitch };
  canvas.setPointerCapture(e.pointerId);
});
canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  // Moving right turns the head right (yaw is positive left); moving down looks down.
  look(drag.yaw - (e.clientX - drag.x) * DRAG_RAD_PER_PX, drag.pitch + (e.clientY - drag.y) * DRAG_RAD_PER_PX, "mouse");
});
const endDrag = () => {
  drag = null;
};
canvas.addEventListener("pointerup", endDrag);
canvas.addEventListener("pointercancel", endDrag);

// -- inputs: the phone's orientation ------------------------------------------------------------
// The device's camera orientation in a y-up frame (as three.js' former
// DeviceOrientationControls): R = Euler(beta, alpha, -gamma, 'YXZ') * Rx(-90 deg) * Rz(-screen).
const euler = new THREE.Euler();
const qDevice = new THREE.Quaternion();
const qScreen = new THREE.Quaternion();
const qWorld = new THREE.Quaternion(-Math.sqrt(0.5), 0, 0, Math.sqrt(0.5));
const zAxis = new THREE.Vector3(0, 0, 1);
const forward = new THREE.Vector3();
let yaw0 = null; // alpha's origin is arbitrary (compass): the first reading looks ahead

function screenAngle() {
  const a = screen.orientation && typeof screen.orientation.angle === "number" ? screen.orientation.angle : window.orientation || 0;
  return THREE.MathUtils.degToRad(a);
}

function onOrientation(e) {
  if (e.alpha === null || e.beta === null || e.gamma === null) return;
  const r = THREE.MathUtils.degToRad;
  euler.set(r(e.beta), r(e.alpha), -r(e.gamma), "YXZ");
  qDevice.setFromEuler(euler).multiply(qWorld).multiply(qScreen.setFromAxisAngle(zAxis, -screenAngle()));
  forward.set(0, 0, -1).applyQuaternion(qDevice);
  const yaw = Math.atan2(-forward.x, -forward.z); // turning left (about +y) is positive
  const pitch = Math.asin(Math.max(-1, Math.min(1, -forward.y))); // looking down is positive
  if (yaw0 === null) yaw0 = yaw;
  look(yaw - yaw0, pitch, "orientation");
}
window.addEventListener("deviceorientation", onOrientation);

const motionButton = $("motion");
if (typeof DeviceOrientationEvent !== "undefined" && typeof DeviceOrientationEvent.requestPermission === "function") {
  // iOS asks the user before a page may read the orientation (from a tap).
  motionButton.hidden = false;
  motionButton.addEventListener("click", async () => {
    try {
      const answer = await DeviceOrientationEvent.requestPermission();
      if (answer !== "granted") message("motion access was refused: use mouse drag, or allow it in the browser settings");
      else motionButton.hidden = true;
    } catch (err) {
      message(`motion access: ${err}`);
    }
  });
}

$("recenter").addEventListener("click", () => {
  yaw0 = null; // the next orientation reading looks ahead
  look(0, 0, hmd.source);
});

$("fullscreen").addEventListener("click", async () => {
  try {
    await document.documentElement.requestFullscreen();
    if (screen.orientation && screen.orientation.lock) await screen.orientation.lock("landscape").catch(() => {});
  } catch (err) {
    message(`fullscreen: ${err}`);
  }
});

// -- inputs: WebXR --------------------------------------------------------------------------------
// In a headset the XR runtime draws each eye from the headset's own pose, so the view is the
// remote scene seen from the robot head's position with the operator's head orientation,
// and that orientation drives the robot head. The rig turns XR's y-up, -z-forward space into
// the remote frame (x forward, z up), like the eye cameras at q = 0.
const rig = new THREE.Group();
rig.quaternion.setFromRotationMatrix(
  new THREE.Matrix4().makeBasis(new THREE.Vector3(0, -1, 0), new THREE.Vector3(0, 0, 1), new THREE.Vector3(-1, 0, 0)),
);
const xrCamera = new THREE.PerspectiveCamera(45, 1, 0.01, 40);
rig.add(xrCamera);
scene.add(rig);
const xrQuat = new THREE.Quaternion();

function xrFrame() {
  if (pending) {
    applyHead(pending);
    const h = pending.head;
    rig.position.set(
      (h.left.position[0] + h.right.position[0]) / 2,
      (h.left.position[1] + h.right.position[1]) / 2,
      (h.left.position[2] + h.right.position[2]) / 2,
    );
    pending = null;
  }
  renderer.setScissorTest(false);
  renderer.render(scene, xrCamera);
  renderer.xr.getCamera().getWorldQuaternion(xrQuat);
  forward.set(0, 0, -1).applyQuaternion(xrQuat); // in the remote frame now
  look(Math.atan2(forward.y, forward.x), Math.atan2(-forward.z, Math.hypot(forward.x, forward.y)), "webxr");
}

if (navigator.xr && navigator.xr.isSessionSupported) {
  navigator.xr
    .isSessionSupported("immersive-vr")
    .then((ok) => {
      if (!ok) return;
      const button = $("xr");
      button.hidden = false;
      button.addEventListener("click", async () => {
        try {
          const session = await navigator.xr.requestSession("immersive-vr");
          renderer.xr.enabled = true;
          renderer.xr.setReferenceSpaceType("local");
          await renderer.xr.setSession(session);
          renderer.setAnimationLoop(xrFrame);
          session.addEventListener("end", () => {
            renderer.setAnimationLoop(null);
            renderer.xr.enabled = false;
            renderer.setScissorTest(true);
            requestAnimationFrame(render);
          });
        } catch (err) {
          message(`WebXR: ${err}`);
        }
      });
    })
    .catch(() => {});
}

// -- start --------------------------------------------------------------------------------------
async function main() {
  const res = await fetch(`${api}/scene`);
  if (!res.ok) {
    message(`GET ${api}/scene: ${res.status} ${await res.text()}`);
    return;
  }
  buildScene(await res.json());
  resize();
  connect();
  requestAnimationFrame(render);
}

main().catch((err) => message(String(err)));
