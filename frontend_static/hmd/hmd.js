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
  // Per drawn head frame: {start, t: draw submitted, done: GPU finished (when probed),
  // shown: when the browser could show it (see draw()), seq, q, received, tick}.
  log: [],
  head: null, // the last head message's head state
  echo: null, // {seq, at}: when the first message answering input seq arrived
  look: { yaw: 0, pitch: 0 }, // the operator's head (what we send)
  seq: 0,
  sentAt: new Map(), // seq -> performance.now() when sent
  latencyMs: null,
  renderMs: null, // the last frame's draw time
  scale: 1, // resolution scale (adaptive unless ?scale=)
  calibrated: false, // the adaptive scale has had its first CALIBRATION samples
  probe: false, // benchmark: wait for the GPU after every draw and log when it finished
  source: "mouse",
  xr: false, // in an immersive WebXR session
  xrFrames: 0,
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
// Resolution: ?scale=S fixes the pixel ratio to S x devicePixelRatio; otherwise it adapts to
// the GPU. Motion-to-photon counts the GPU's time for the draw, and a GPU that cannot draw
// both eyes well within a display frame (software WebGL, a weak phone) adds that time to
// every head turn, so every SAMPLE_EVERY-th draw (and the first CALIBRATION ones) waits for
// the GPU to finish (a one-pixel readback) and the scale moves the draw's GPU time towards
// TARGET_DRAW_MS: the pixel count, and roughly the time, go with scale^2.
const DPR = Math.min(window.devicePixelRatio || 1, 2);
const FIXED_SCALE = Number(params.get("scale")) > 0 ? Math.min(1, Number(params.get("scale"))) : null;
const TARGET_DRAW_MS = 8;
const SAMPLE_EVERY = 30;
const CALIBRATION = 8;
const MIN_SCALE = 0.25;
let scale = FIXED_SCALE ?? 1;
renderer.setPixelRatio(DPR * scale);
renderer.setScissorTest(true);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1b2430);
// Light: a sky/ground hemisphere about the remote +z and a sun towards SUN_DIR. Lambert
// shading is done per vertex (Gouraud, `litMaterial`) and, for the flat floor (one colour),
// once: software WebGL pays for every fragment's shader, and these small curved geoms look
// the same lit per vertex.
const SKY = new THREE.Color(0xffffff).multiplyScalar(1.6);
const GROUND = new THREE.Color(0x404850).multiplyScalar(1.6);
const SUN = new THREE.Color(0xffffff).multiplyScalar(1.4);
const SUN_DIR = new THREE.Vector3(0.5, 0.3, 2.0).normalize();
const hemisphere = new THREE.HemisphereLight(SKY, GROUND, 1); // for the transparent geoms
hemisphere.position.set(0, 0, 1); // its sky direction
scene.add(hemisphere);
const sun = new THREE.DirectionalLight(SUN, 1);
sun.position.copy(SUN_DIR);
scene.add(sun);

// Lambert's diffuse (as three.js: albedo / pi x irradiance) of a surface with unit normal n.
function lambert(albedo, n) {
  const sky = 0.5 * n.z + 0.5;
  const irradiance = GROUND.clone().lerp(SKY, sky).add(SUN.clone().multiplyScalar(Math.max(0, n.dot(SUN_DIR))));
  return albedo.clone().multiply(irradiance).multiplyScalar(1 / Math.PI);
}

// Vertex colours lit per vertex; skinned (each vertex through its body's pose).
function litMaterial() {
  return new THREE.ShaderMaterial({
    vertexColors: true,
    uniforms: {
      sky: { value: SKY },
      ground: { value: GROUND },
      sunColor: { value: SUN },
      sunDir: { value: SUN_DIR },
    },
    vertexShader: `
      #include <common>
      #include <skinning_pars_vertex>
      uniform vec3 sky, ground, sunColor, sunDir;
      varying vec3 vLit;
      void main() {
        #include <skinbase_vertex>
        #include <beginnormal_vertex>
        #include <skinnormal_vertex>
        #include <begin_vertex>
        #include <skinning_vertex>
        #include <project_vertex>
        vec3 n = normalize(objectNormal); // the mesh is at the origin: world = object frame
        vec3 irradiance = mix(ground, sky, 0.5 * n.z + 0.5) + sunColor * max(dot(n, sunDir), 0.0);
        vLit = color * irradiance * RECIPROCAL_PI;
      }`,
    fragmentShader: `
      varying vec3 vLit;
      void main() {
        gl_FragColor = vec4(vLit, 1.0);
        #include <colorspace_fragment>
      }`,
  });
}
const GRID_SIZE = 4; // [m]
const bodies = []; // body index -> THREE.Group, posed from the stream

function geometryOf(g) {
  const s = g.size;
  switch (g.type) {
    case "box":
      return new THREE.BoxGeometry(2 * s[0], 2 * s[1], 2 * s[2]);
    case "sphere":
      return new THREE.SphereGeometry(s[0], 16, 10);
    case "ellipsoid":
      return new THREE.SphereGeometry(1, 16, 10).scale(s[0], s[1], s[2]);
    case "capsule": // MuJoCo: along local z; three.js: along y
      return new THREE.CapsuleGeometry(s[0], 2 * s[1], 4, 12).rotateX(Math.PI / 2);
    case "cylinder":
      return new THREE.CylinderGeometry(s[0], s[0], 2 * s[1], 16).rotateX(Math.PI / 2);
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

// All opaque geoms of all bodies in one geometry, each vertex in its body's frame and tied
// to that body as to a bone (skinning with one weight): one draw call per eye however many
// geoms and bodies (software WebGL pays per draw call far more than per triangle). `parts`:
// {geometry, matrix (geom in body), rgb, body}.
function mergeGeometries(parts) {
  let vertices = 0;
  let indices = 0;
  for (const { geometry } of parts) {
    vertices += geometry.attributes.position.count;
    indices += geometry.index ? geometry.index.count : geometry.attributes.position.count;
  }
  const position = new Float32Array(3 * vertices);
  const normal = new Float32Array(3 * vertices);
  const color = new Float32Array(3 * vertices);
  const skinIndex = new Uint16Array(4 * vertices);
  const skinWeight = new Float32Array(4 * vertices);
  const index = new Uint32Array(indices);
  let v = 0;
  let i = 0;
  for (const { geometry, matrix, rgb, body } of parts) {
    const g = geometry.clone().applyMatrix4(matrix);
    const n = g.attributes.position.count;
    position.set(g.attributes.position.array, 3 * v);
    normal.set(g.attributes.normal.array, 3 * v);
    for (let k = v; k < v + n; k++) {
      color.set(rgb, 3 * k);
      skinIndex[4 * k] = body;
      skinWeight[4 * k] = 1;
    }
    if (g.index) for (let k = 0; k < g.index.count; k++) index[i++] = v + g.index.array[k];
    else for (let k = 0; k < n; k++) index[i++] = v + k;
    v += n;
    g.dispose();
  }
  const merged = new THREE.BufferGeometry();
  merged.setAttribute("position", new THREE.BufferAttribute(position, 3));
  merged.setAttribute("normal", new THREE.BufferAttribute(normal, 3));
  merged.setAttribute("color", new THREE.BufferAttribute(color, 3));
  merged.setAttribute("skinIndex", new THREE.BufferAttribute(skinIndex, 4));
  merged.setAttribute("skinWeight", new THREE.BufferAttribute(skinWeight, 4));
  merged.setIndex(new THREE.BufferAttribute(index, 1));
  return merged;
}

function buildScene(desc) {
  for (let b = 0; b < desc.bodies.length; b++) {
    const bone = new THREE.Bone(); // a body, posed from the stream; the bone of its geoms
    bone.name = desc.bodies[b];
    scene.add(bone);
    bodies.push(bone);
  }
  const opaque = [];
  for (const g of desc.geoms) {
    const geometry = geometryOf(g);
    const [r, gr, b, a] = g.rgba;
    if (!geometry || a <= 1e-3) continue; // alpha 0: hidden
    const place = new THREE.Object3D();
    place.position.fromArray(g.position);
    place.quaternion.set(g.wxyz[1], g.wxyz[2], g.wxyz[3], g.wxyz[0]);
    place.name = g.name;
    if (g.type === "plane") {
      const up = new THREE.Vector3(0, 0, 1).applyQuaternion(place.quaternion); // a static plane
      const floor = new THREE.Mesh(geometry, new THREE.MeshBasicMaterial({ color: lambert(new THREE.Color(0x2c3e50), up) }));
      // A 0.25 m grid over GRID_SIZE around the robot: beyond it the lines are sub-pixel
      // moire, and each costs the rasteriser (software WebGL) for nothing.
      const side = Math.min(geometry.parameters.width, GRID_SIZE);
      const grid = new THREE.GridHelper(side, Math.round(side / 0.25), 0x8899aa, 0x51606e);
      grid.rotateX(Math.PI / 2); // GridHelper lies in x-z; the MuJoCo plane in x-y
      grid.position.z = 0.001;
      place.add(floor, grid);
      bodies[g.body].add(place);
    } else if (a < 1) {
      const material = new THREE.MeshLambertMaterial({ color: new THREE.Color(r, gr, b), transparent: true, opacity: a });
      place.add(new THREE.Mesh(geometry, material));
      bodies[g.body].add(place);
    } else {
      place.updateMatrix();
      opaque.push({ geometry, matrix: place.matrix, rgb: [r, gr, b], body: g.body });
    }
  }
  if (opaque.length === 0) return;
  const mesh = new THREE.SkinnedMesh(mergeGeometries(opaque), litMaterial());
  for (const { geometry } of opaque) geometry.dispose();
  mesh.name = "opaque geoms";
  mesh.frustumCulled = false; // its bounds move with the bodies
  scene.add(mesh);
  // Bone inverses and bind matrix identity: a vertex goes through its body's world pose.
  mesh.bind(new THREE.Skeleton(bodies, bodies.map(() => new THREE.Matrix4())), new THREE.Matrix4());
}

// -- the eyes ---------------------------------------------------------------------------------
const eyes = {
  left: new THREE.PerspectiveCamera(45, 1, 0.01, 40),
  right: new THREE.PerspectiveCamera(45, 1, 0.01, 40),
};
const EYE_NAMES = ["left", "right"];
const EYE_CAMS = [eyes.left, eyes.right];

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
  for (const name of EYE_NAMES) {
    if (eyes[name].fov !== h.fovy) {
      eyes[name].fov = h.fovy;
      eyes[name].updateProjectionMatrix();
      updateEps();
    }
    poseCamera(eyes[name], h[name]);
  }
}

function resize() {
  const w = window.innerWidth;
  const h = window.innerHeight;
  renderer.setSize(w, h, false);
  for (const cam of EYE_CAMS) {
    cam.aspect = w / 2 / h;
    cam.updateProjectionMatrix();
  }
  updateEps();
  dirty = true;
}
window.addEventListener("resize", resize);

// -- drawing ----------------------------------------------------------------------------------
// A head message is drawn only if it changes what the eyes see: stream messages come at the
// stream's rate even when nothing moves, and a draw that shows nothing new only keeps the GPU
// busy when the next head turn arrives. Unchanged = no body or eye turned by more than
// VIEW_EPS_PX of a rendered pixel (a quaternion component by half that angle) or moved by
// that angle seen at NEAR_M, against the last drawn frame.
// A changed message is drawn at once if nothing was drawn since the last animation frame
// (the GPU is then idle and the next frame shows it), else at the next animation frame: at
// most about one draw per display frame.
const VIEW_EPS_PX = 0.3;
const NEAR_M = 0.25;
let posEps = 0; // [m]
let quatEps = 0;

function updateEps() {
  const pixel = THREE.MathUtils.degToRad(eyes.left.fov) / (window.innerHeight * renderer.getPixelRatio()); // [rad]
  quatEps = (VIEW_EPS_PX * pixel) / 2;
  posEps = VIEW_EPS_PX * pixel * NEAR_M;
}
const viewSize = new THREE.Vector2();
const probePixel = new Uint8Array(4);
let drawnPoses = null; // Float64Array: per body xpos, xquat; per eye position, wxyz; fovy
let pending = null; // the newest changed head message not yet drawn
let pendingAt = 0;
let dirty = true; // redraw needed (resize, calibration) even without a new head message
let drewThisFrame = false;
const toCommit = []; // log entries drawn outside an animation frame, shown at the next one
let draws = 0;
let costEma = null; // GPU time of the sampled draws [ms]
let calibrating = CALIBRATION;
let hudMsg = null;
let hudAt = -Infinity;

function poseCount(msg) {
  return 7 * msg.bodies.xpos.length + 15;
}

// Copy msg's poses into out (or, with out null, whether they differ from drawnPoses).
function comparePoses(msg, out) {
  const ref = drawnPoses;
  let k = 0;
  let changed = false;
  const put = (v, eps) => {
    if (out) out[k] = v;
    else if (Math.abs(v - ref[k]) > eps) changed = true;
    k++;
  };
  const { xpos, xquat } = msg.bodies;
  for (let b = 0; b < xpos.length && !changed; b++) {
    for (let i = 0; i < 3; i++) put(xpos[b][i], posEps);
    for (let i = 0; i < 4; i++) put(xquat[b][i], quatEps);
  }
  for (const name of EYE_NAMES) {
    const e = msg.head[name];
    for (let i = 0; i < 3; i++) put(e.position[i], posEps);
    for (let i = 0; i < 4; i++) put(e.wxyz[i], quatEps);
  }
  put(msg.head.fovy, 1e-9);
  return changed;
}

function viewChanged(msg) {
  if (!drawnPoses || drawnPoses.length !== poseCount(msg)) return true;
  return comparePoses(msg, null);
}

function setScale(next) {
  if (next === scale) return;
  scale = next;
  hmd.scale = scale;
  renderer.setPixelRatio(DPR * scale);
  resize();
}

function adapt(cost) {
  // The draw's GPU time goes with the pixel count (scale^2): aim at TARGET_DRAW_MS.
  costEma = costEma === null ? cost : costEma + 0.5 * (cost - costEma);
  if (calibrating > 0 && --calibrating === 0) hmd.calibrated = true;
  if (FIXED_SCALE !== null) return;
  const ratio = Math.sqrt(TARGET_DRAW_MS / Math.max(costEma, 0.1));
  if (ratio < 0.9 || (ratio > 1.25 && scale < 1)) {
    setScale(Math.max(MIN_SCALE, Math.min(1, scale * Math.max(0.5, Math.min(1.25, ratio)))));
    costEma = null; // a new scale, new samples
  }
}

// Draw both eyes from the pending head message (if any); `inFrame`: called from an
// animation frame (whose commit follows at once) rather than from a stream message.
function draw(inFrame) {
  dirty = false;
  drewThisFrame = true;
  const msg = pending;
  pending = null;
  if (msg) {
    applyHead(msg);
    if (!drawnPoses || drawnPoses.length !== poseCount(msg)) drawnPoses = new Float64Array(poseCount(msg));
    comparePoses(msg, drawnPoses);
  }
  const start = performance.now();
  renderer.getSize(viewSize);
  const half = Math.floor(viewSize.x / 2);
  for (let i = 0; i < 2; i++) {
    renderer.setViewport(i * half, 0, half, viewSize.y);
    renderer.setScissor(i * half, 0, half, viewSize.y);
    renderer.render(scene, EYE_CAMS[i]);
  }
  const t = performance.now();
  hmd.frames += 1;
  hmd.renderMs = t - start;
  draws += 1;
  const sample = calibrating > 0 || draws % SAMPLE_EVERY === 0;
  let done = null;
  if (sample || hmd.probe) {
    // A one-pixel readback returns when the GPU has finished the draw.
    const gl = renderer.getContext();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, probePixel);
    done = performance.now();
  }
  if (msg) {
    const h = msg.head;
    const sent = hmd.sentAt.get(h.seq);
    if (sent !== undefined) {
      hmd.latencyMs = (done ?? t) - sent;
      hmd.sentAt.delete(h.seq);
    }
    // The browser shows a canvas draw in the frame its next animation frame begins (the
    // commit), and not before the GPU has finished it.
    const entry = { start, t, done, shown: inFrame ? (done ?? t) : null, seq: h.seq, q: h.q, received: pendingAt, tick: msg.tick };
    if (!inFrame) toCommit.push(entry);
    hmd.log.push(entry);
    if (hmd.log.length > 4000) hmd.log.splice(0, 1000);
    hudMsg = msg;
  }
  if (sample) adapt(done - start); // after the log: a new scale redraws at the next frame
}

function frame() {
  if (renderer.xr.isPresenting) return;
  requestAnimationFrame(frame);
  const now = performance.now();
  for (const e of toCommit) e.shown = Math.max(e.done ?? e.t, now);
  toCommit.length = 0;
  drewThisFrame = false;
  if (calibrating > 0) dirty = true;
  if (pending || dirty) draw(true);
  // The HUD's text at 5 Hz: each change repaints it, which software compositing pays for.
  if (hudMsg && now - hudAt > 200) {
    hud(hudMsg);
    hudMsg = null;
    hudAt = now;
  }
}

// A head message from the stream: keep it if the view changed, and draw it at once when idle.
function onHead(msg) {
  if (!hmd.head || msg.head.seq !== hmd.head.seq) hmd.echo = { seq: msg.head.seq, at: performance.now() };
  hmd.head = msg.head;
  if (!viewChanged(msg)) return;
  pending = msg;
  pendingAt = performance.now();
  if (!drewThisFrame && !renderer.xr.isPresenting) draw(false);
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
      onHead(msg);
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
  hmd.xrFrames += 1;
  // The XR camera's world matrix (rig x headset pose) as the draw set it: not
  // getWorldQuaternion, which recomputes it from the parentless camera's own matrix.
  xrQuat.setFromRotationMatrix(renderer.xr.getCamera().matrixWorld);
  forward.set(0, 0, -1).applyQuaternion(xrQuat); // in the remote frame now
  look(Math.atan2(forward.y, forward.x), Math.atan2(-forward.z, Math.hypot(forward.x, forward.y)), "webxr");
}

// The views XR drew last (tests): per eye its position [m] and forward direction in the
// remote frame.
hmd.xrViews = () =>
  renderer.xr.getCamera().cameras.map((c) => ({
    position: new THREE.Vector3().setFromMatrixPosition(c.matrixWorld).toArray(),
    forward: new THREE.Vector3(0, 0, -1).transformDirection(c.matrixWorld).toArray(),
  }));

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
          hmd.xr = true;
          session.addEventListener("end", () => {
            hmd.xr = false;
            renderer.setAnimationLoop(null);
            renderer.xr.enabled = false;
            renderer.setScissorTest(true);
            requestAnimationFrame(frame);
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
  requestAnimationFrame(frame);
}

main().catch((err) => message(String(err)));
