// kinevo replay: plays the recorded poses of every body of the scene (see src/viewer/mod.rs).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const data = JSON.parse(document.getElementById("replay").textContent);
const [POSITION_UNIT, ROTATION_UNIT] = data.scale;
const COLOURS = {
  table: 0x5b8fa8,
  ball: 0xf06a1d,
  link: 0xb9bec6,
  joint: 0x6b7280,
  phalanx: 0xd5d8dd,
  touching: 0x2fb84f,
  goal: 0x8e44ad,
};

// Scene, camera (z up, as the simulation's root frame), lights.
const container = document.getElementById("scene");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(window.innerWidth, window.innerHeight);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf7f7f5);
const camera = new THREE.PerspectiveCamera(
  data.camera.fov, window.innerWidth / window.innerHeight, 0.01, 20);
camera.up.set(0, 0, 1);
camera.position.set(...data.camera.eye);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(...data.camera.target);
controls.update();
scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8a8a, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.4);
sun.position.set(-1, -1.5, 3);
scene.add(sun);
const grid = new THREE.GridHelper(2, 20, 0xcccccc, 0xe2e2e2);
grid.rotation.x = Math.PI / 2;
grid.position.z = -0.6;
scene.add(grid);
window.addEventListener("resize", () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
});

// The bodies: a group per body, posed each step; a mesh per collider, in the body's frame.
const materials = {};
const material = (role) =>
  (materials[role] ??= new THREE.MeshLambertMaterial({ color: COLOURS[role] }));
const Y = new THREE.Vector3(0, 1, 0);
function partMesh(part, role) {
  const s = part.shape;
  const frame = new THREE.Group();
  frame.position.set(...part.translation);
  frame.quaternion.set(...part.rotation);
  let mesh;
  if (s.kind === "cuboid") {
    const [x, y, z] = s.half_extents;
    mesh = new THREE.Mesh(new THREE.BoxGeometry(2 * x, 2 * y, 2 * z), material(role));
  } else if (s.kind === "ball") {
    mesh = new THREE.Mesh(new THREE.SphereGeometry(s.radius, 32, 16), material(role));
  } else {
    const a = new THREE.Vector3(...s.a);
    const b = new THREE.Vector3(...s.b);
    const axis = b.clone().sub(a);
    mesh = new THREE.Mesh(
      new THREE.CapsuleGeometry(s.radius, axis.length(), 6, 16), material(role));
    mesh.position.copy(a.clone().add(b).multiplyScalar(0.5));
    if (axis.length() > 0) mesh.quaternion.setFromUnitVectors(Y, axis.normalize());
  }
  frame.add(mesh);
  return { frame, mesh, role, touch: part.touch };
}
const bodies = data.bodies.map((body) => {
  const group = new THREE.Group();
  const parts = body.parts.map((p) => partMesh(p, body.role));
  for (const p of parts) group.add(p.frame);
  if (parts.length === 0) {
    // A link with no collider: the joint between its neighbours.
    group.add(new THREE.Mesh(new THREE.SphereGeometry(0.016, 16, 8), material("joint")));
  }
  scene.add(group);
  return { body, group, parts };
});
const table = bodies.find((b) => b.body.role === "table");
if (data.goal) {
  const ring = new THREE.Mesh(new THREE.RingGeometry(0.03, 0.04, 48),
    new THREE.MeshBasicMaterial({ color: COLOURS.goal, side: THREE.DoubleSide }));
  ring.position.set(data.goal[0], data.goal[1], data.goal[2] + 0.001);
  scene.add(ring);
}

// The trials: poses decoded once per trial.
function decodePoses(trial) {
  if (trial.decoded) return trial.decoded;
  const bytes = Uint8Array.from(atob(trial.poses), (c) => c.charCodeAt(0));
  const view = new DataView(bytes.buffer);
  const out = new Float32Array(bytes.length / 2);
  for (let i = 0; i < out.length; i++) {
    out[i] = view.getInt16(2 * i, true) * (i % 7 < 3 ? POSITION_UNIT : ROTATION_UNIT);
  }
  trial.decoded = out;
  return out;
}

const ui = {
  title: document.getElementById("title"),
  trial: document.getElementById("trial"),
  play: document.getElementById("play"),
  step: document.getElementById("step"),
  clock: document.getElementById("clock"),
  speed: document.getElementById("speed"),
  summary: document.getElementById("summary"),
  values: document.getElementById("values"),
  touch: document.getElementById("touch"),
};
ui.title.textContent = data.title;
data.trials.forEach((t, k) => ui.trial.add(new Option(t.label, String(k))));
const touchCells = data.touch_names.map((name) => {
  const cell = document.createElement("span");
  cell.textContent = name;
  ui.touch.appendChild(cell);
  return cell;
});
const row = (name, value) => {
  const tr = document.createElement("tr");
  const n = document.createElement("td");
  const v = document.createElement("td");
  n.textContent = name;
  v.className = "v";
  v.textContent = value;
  tr.append(n, v);
  return tr;
};

let trial = data.trials[0];
let step = 0;
let playing = false;
let clock = 0; // seconds of trial time since the current step began

function show(k) {
  step = Math.max(0, Math.min(trial.steps - 1, k));
  ui.step.value = String(step);
  const poses = decodePoses(trial);
  const stride = 7 * bodies.length;
  bodies.forEach((b, i) => {
    const o = step * stride + 7 * i;
    b.group.position.set(poses[o], poses[o + 1], poses[o + 2]);
    b.group.quaternion.set(poses[o + 3], poses[o + 4], poses[o + 5], poses[o + 6]).normalize();
  });
  const tableOn = trial.table_on[step] === "1";
  if (table) table.group.visible = tableOn;
  const touching = trial.touch[step];
  for (const b of bodies) {
    for (const p of b.parts) {
      if (p.touch === null || p.touch === undefined) continue;
      p.mesh.material = material(touching & (1 << p.touch) ? "touching" : p.role);
    }
  }
  touchCells.forEach((cell, k) => cell.classList.toggle("on", (touching & (1 << k)) !== 0));
  const phase = trial.phase ? ` · teacher: ${trial.phase[step]}` : "";
  ui.clock.textContent = `step ${step} / ${trial.steps - 1} · t = ${(step * data.dt).toFixed(2)} s`
    + ` · table ${tableOn ? "on" : "off"}${phase}`;
  ui.values.replaceChildren(
    ...trial.series.map((s) => row(s.name, s.values[step].toFixed(4))));
}

function selectTrial(k) {
  trial = data.trials[k];
  ui.trial.value = String(k);
  ui.step.max = String(trial.steps - 1);
  ui.summary.replaceChildren(
    ...trial.summary.map(([name, value]) => row(name, value.toFixed(4))));
  show(Math.min(step, trial.steps - 1));
}

function setPlaying(on) {
  playing = on;
  ui.play.textContent = on ? "pause" : "play";
  if (on && step >= trial.steps - 1) show(0);
  clock = 0;
}

ui.trial.addEventListener("change", () => selectTrial(Number(ui.trial.value)));
ui.step.addEventListener("input", () => {
  setPlaying(false);
  show(Number(ui.step.value));
});
ui.play.addEventListener("click", () => setPlaying(!playing));
window.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLSelectElement) return;
  if (e.key === " ") { e.preventDefault(); setPlaying(!playing); }
  if (e.key === "ArrowRight") { setPlaying(false); show(step + 1); }
  if (e.key === "ArrowLeft") { setPlaying(false); show(step - 1); }
});

// "#trial=K&step=S" opens the selector's K-th trial paused at step S (both from 0, as the CSV's
// steps), through the selector and the slider as a user would set them.
const wanted = new URLSearchParams(location.hash.slice(1));
selectTrial(Math.max(0, Math.min(data.trials.length - 1, Number(wanted.get("trial") ?? 0))));
if (wanted.has("step")) {
  ui.step.value = wanted.get("step");
  ui.step.dispatchEvent(new Event("input"));
} else {
  setPlaying(true);
}

let last = performance.now();
renderer.setAnimationLoop((now) => {
  const elapsed = Math.min(0.1, (now - last) / 1000);
  last = now;
  if (playing) {
    clock += elapsed * Number(ui.speed.value);
    const advance = Math.floor(clock / data.dt);
    if (advance > 0) {
      clock -= advance * data.dt;
      show(step + advance);
      if (step >= trial.steps - 1) setPlaying(false);
    }
  }
  controls.update();
  renderer.render(scene, camera);
});
