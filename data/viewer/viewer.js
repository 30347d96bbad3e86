// dse's 3-D trajectory viewer: the arm drawn as capsules between its joint origins, or as its
// links' meshes where the scene has them, animated over the waypoints of named groups of
// trajectories (demos, each method's rollouts, ...), every trajectory's flange path as a line. The
// scene is the JSON that dse::writeViewPage embeds (dse/view/view_scene_json.hpp documents its
// fields); positions are metres in the robot's base frame, z up. bundle.mjs bundles this file with
// three.js into the page template.
//
// window.dseView is the page's interface for scripts and the browser tests (tests/browser):
// stats(), setStep(k), setLayout('overlay' | 'side'), pick(group, index), play(), pause(),
// setMeshes(shown), meshPose(group, mesh), screenPoint(group, index, step) and tooltip().
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { Line2 } from 'three/addons/lines/Line2.js';
import { LineGeometry } from 'three/addons/lines/LineGeometry.js';
import { LineMaterial } from 'three/addons/lines/LineMaterial.js';

const PALETTE = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#17becf',
  '#bcbd22', '#7f7f7f'];
const SECONDS_PER_PASS = 4;  // playback: one pass over the longest trajectory
const PANEL_WIDTH = 320;     // the panel covers the left of the canvas: the scene is centred right of it
// Paths in screen pixels (WebGL draws 1-pixel lines only, hence three's Line2): the picked or hovered
// path wide and opaque, the others thin and faint.
const PATH_WIDTH = 1.5;
const STRONG_PATH_WIDTH = 3.5;
// A mesh's normals: the mean of its faces' around each vertex, within this angle of the face's own
// (smooth surfaces stay smooth, a box keeps its edges).
const CREASE_ANGLE = Math.PI / 6;

const $ = (id) => document.getElementById(id);

function showMessage(text) {
  const box = $('dse-message');
  box.textContent = text;
  box.hidden = false;
}

// The little-endian numbers of a base64 string: Float32Array, Uint16Array or Uint32Array.
function decodeArray(text, Type, count, what) {
  const binary = atob(text);
  if (binary.length !== count * Type.BYTES_PER_ELEMENT)
    throw new Error(`${what}: ${binary.length} bytes for ${count} values`);
  const view = new DataView(Uint8Array.from(binary, (c) => c.charCodeAt(0)).buffer);
  const out = new Type(count);
  const read = Type === Float32Array ? (o) => view.getFloat32(o, true)
    : Type === Uint16Array ? (o) => view.getUint16(o, true) : (o) => view.getUint32(o, true);
  for (let i = 0; i < count; ++i) out[i] = read(i * Type.BYTES_PER_ELEMENT);
  return out;
}

// The scene's meshes decoded and checked: positions, triangle indices, the posed point of each.
function readMeshes(scene) {
  scene.posed = scene.posed ?? [];
  scene.meshes = scene.meshes ?? [];
  scene.notes = scene.notes ?? [];
  scene.meshes.forEach((m, i) => {
    const what = `meshes[${i}] (link ${m.link})`;
    m.slot = scene.posed.indexOf(m.point);
    if (m.slot < 0) throw new Error(`${what}: point ${m.point} is not posed`);
    if (m.origin.length !== 7 || m.scale.length !== 3) throw new Error(`${what}: origin or scale of the wrong size`);
    m.positions = decodeArray(m.vertices, Float32Array, m.vertexCount * 3, what + ' vertices');
    m.indices = decodeArray(m.triangles, m.index === 'uint16' ? Uint16Array : Uint32Array, m.triangleCount * 3,
      what + ' triangles');
    for (const k of m.indices) if (k >= m.vertexCount) throw new Error(`${what}: index ${k} of ${m.vertexCount}`);
  });
}

// An indexed mesh as a non-indexed geometry with crease normals (CREASE_ANGLE).
function meshGeometry(m) {
  const p = m.positions;
  const idx = m.indices;
  const triangles = idx.length / 3;
  const face = new Float32Array(triangles * 3);  // area-weighted normals
  const unit = new Float32Array(triangles * 3);
  const a = new THREE.Vector3();
  const b = new THREE.Vector3();
  const c = new THREE.Vector3();
  for (let t = 0; t < triangles; ++t) {
    a.fromArray(p, idx[3 * t] * 3);
    b.fromArray(p, idx[3 * t + 1] * 3);
    c.fromArray(p, idx[3 * t + 2] * 3);
    c.sub(b);
    a.sub(b);
    c.cross(a);  // (c - b) x (a - b): counter-clockwise faces point out
    c.toArray(face, 3 * t);
    c.normalize().toArray(unit, 3 * t);
  }
  // The faces of each vertex (compressed rows).
  const start = new Uint32Array(m.vertexCount + 1);
  for (const k of idx) ++start[k + 1];
  for (let v = 0; v < m.vertexCount; ++v) start[v + 1] += start[v];
  const fill = start.slice(0, m.vertexCount);
  const faces = new Uint32Array(idx.length);
  idx.forEach((k, i) => (faces[fill[k]++] = Math.floor(i / 3)));
  const positions = new Float32Array(idx.length * 3);
  const normals = new Float32Array(idx.length * 3);
  const cos = Math.cos(CREASE_ANGLE);
  const n = new THREE.Vector3();
  for (let i = 0; i < idx.length; ++i) {
    const v = idx[i];
    const t = Math.floor(i / 3);
    n.set(0, 0, 0);
    for (let j = start[v]; j < start[v + 1]; ++j) {
      const u = faces[j];
      const dot = unit[3 * u] * unit[3 * t] + unit[3 * u + 1] * unit[3 * t + 1] + unit[3 * u + 2] * unit[3 * t + 2];
      if (u !== t && dot < cos) continue;
      n.x += face[3 * u];
      n.y += face[3 * u + 1];
      n.z += face[3 * u + 2];
    }
    if (n.lengthSq() === 0) n.fromArray(unit, 3 * t);
    n.normalize().toArray(normals, 3 * i);
    positions[3 * i] = p[3 * v];
    positions[3 * i + 1] = p[3 * v + 1];
    positions[3 * i + 2] = p[3 * v + 2];
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(positions, 3));
  geometry.setAttribute('normal', new THREE.BufferAttribute(normals, 3));
  geometry.computeBoundingSphere();
  return geometry;
}

// The embedded scene, checked for what the drawing relies on; throws naming the field.
function readScene() {
  const text = $('dse-view-data').textContent;
  let scene;
  try {
    scene = JSON.parse(text);
  } catch (e) {
    throw new Error('the page holds no scene (an unfilled template?): ' + e.message);
  }
  if (scene.format !== 'dse-view' || scene.version !== 1) throw new Error('not a dse-view scene of version 1');
  const points = scene.points.length;
  if (points < 2) throw new Error('a scene needs at least 2 points per waypoint');
  readMeshes(scene);
  const posed = scene.meshes.length ? scene.posed.length : 0;
  scene.groups.forEach((group, g) => {
    group.trajectories.forEach((t, i) => {
      if (t.xyz.length !== t.steps * points * 3 || t.steps < 1)
        throw new Error(`groups[${g}].trajectories[${i}]: ${t.xyz.length} coordinates for ${t.steps} steps`);
      t.xyz = Float32Array.from(t.xyz);
      if (posed && t.quat?.length !== t.steps * posed * 4)
        throw new Error(`groups[${g}].trajectories[${i}]: ${t.quat?.length} quaternion values for ${t.steps} steps`);
      if (posed) t.quat = Float32Array.from(t.quat);
    });
  });
  return scene;
}

// One group's objects: every trajectory's flange path, and the arm of the picked trajectory.
class GroupView {
  constructor(group, index, pointCount, radius, meshes) {
    this.group = group;
    this.index = index;
    this.pointCount = pointCount;
    this.meshes = meshes;  // {scene: the scene's meshes, geometries, posed: the posed points}
    this.showMeshes = true;
    this.color = new THREE.Color(PALETTE[index % PALETTE.length]);
    this.node = new THREE.Group();
    this.picked = 0;
    this.visible = true;
    this.paths = group.trajectories.map((t, i) => {
      const flange = new Float32Array(t.steps * 3);
      for (let k = 0; k < t.steps; ++k)
        for (let c = 0; c < 3; ++c) flange[3 * k + c] = t.xyz[(k * pointCount + pointCount - 1) * 3 + c];
      const geometry = new LineGeometry();
      geometry.setPositions(t.steps > 1 ? flange : [...flange, ...flange]);
      const material = new LineMaterial({ color: this.color, linewidth: PATH_WIDTH, transparent: true });
      const line = new Line2(geometry, material);
      line.userData = { group: index, trajectory: i };
      this.node.add(line);
      return line;
    });
    this.arm = this.makeArm(radius);
    this.node.add(this.arm.root);
    this.styleArm(false);
    this.stylePaths(-1);
  }

  makeArm(radius) {
    const root = new THREE.Group();
    const material = new THREE.MeshStandardMaterial({ color: this.color, roughness: 0.55, metalness: 0.05 });
    const jointMaterial = new THREE.MeshStandardMaterial({ color: this.color.clone().multiplyScalar(0.55),
      roughness: 0.5 });
    const cylinder = new THREE.CylinderGeometry(radius, radius, 1, 20, 1, true);
    const sphere = new THREE.SphereGeometry(radius * 1.12, 20, 14);
    const links = [];
    const joints = [];
    // Each posed point's frame, holding the meshes of the links that move with it.
    const meshMaterial = new THREE.MeshStandardMaterial({ color: this.color.clone().lerp(new THREE.Color('#ffffff'),
      0.2), roughness: 0.5, metalness: 0.1, side: THREE.DoubleSide });
    const anchors = this.meshes.posed.map(() => new THREE.Group());
    this.meshed = new Array(this.pointCount).fill(false);
    const meshes = this.meshes.scene.map((m, i) => {
      const mesh = new THREE.Mesh(this.meshes.geometries[i], meshMaterial);
      mesh.position.fromArray(m.origin, 0);
      mesh.quaternion.fromArray(m.origin, 3).normalize();
      mesh.scale.fromArray(m.scale);
      mesh.userData = { mesh: i };
      anchors[m.slot].add(mesh);
      this.meshed[m.point] = true;
      return mesh;
    });
    for (const anchor of anchors) root.add(anchor);
    for (let p = 0; p < this.pointCount; ++p) {
      const joint = new THREE.Mesh(sphere, jointMaterial);
      joints.push(joint);
      root.add(joint);
      if (p + 1 < this.pointCount) {
        const link = new THREE.Mesh(cylinder, material);
        links.push(link);
        root.add(link);
      }
    }
    return { root, links, joints, anchors, meshes, material, jointMaterial, meshMaterial };
  }

  // The picked trajectory opaque when this group is the picker's, a little translucent otherwise.
  styleArm(selected) {
    for (const m of [this.arm.material, this.arm.jointMaterial, this.arm.meshMaterial]) {
      m.transparent = !selected;
      m.opacity = selected ? 1 : 0.3;
      m.depthWrite = selected;
      m.needsUpdate = true;
    }
  }

  stylePaths(hovered) {
    this.paths.forEach((line, i) => {
      const strong = i === this.picked || i === hovered;
      line.material.opacity = strong ? 1 : 0.45;
      line.material.linewidth = strong ? STRONG_PATH_WIDTH : PATH_WIDTH;
      line.renderOrder = strong ? 1 : 0;
    });
  }

  point(t, step, p, out) {
    const k = Math.min(step, t.steps - 1);
    const o = (k * this.pointCount + p) * 3;
    return out.set(t.xyz[o], t.xyz[o + 1], t.xyz[o + 2]);
  }

  // Poses the arm at `step` (a shorter trajectory holds its last waypoint).
  setStep(step) {
    const t = this.group.trajectories[this.picked];
    if (!t) return;
    const a = new THREE.Vector3();
    const b = new THREE.Vector3();
    const up = new THREE.Vector3(0, 1, 0);
    // A point's link drawn as its meshes replaces the capsule to the next point; a joint's sphere
    // stays where a capsule ends.
    const capsule = (p) => p >= 0 && p + 1 < this.pointCount && !(this.showMeshes && this.meshed[p]);
    const k = Math.min(step, t.steps - 1);
    const posed = this.meshes.posed.length;
    this.arm.anchors.forEach((anchor, i) => {
      anchor.visible = this.showMeshes;
      this.point(t, step, this.meshes.posed[i], anchor.position);
      anchor.quaternion.fromArray(t.quat, (k * posed + i) * 4).normalize();  // 5 decimals: renormalised
    });
    for (let p = 0; p < this.pointCount; ++p) {
      this.point(t, step, p, a);
      this.arm.joints[p].position.copy(a);
      this.arm.joints[p].visible = capsule(p) || capsule(p - 1);
      if (p + 1 === this.pointCount) break;
      this.point(t, step, p + 1, b);
      const link = this.arm.links[p];
      const length = a.distanceTo(b);
      link.visible = length > 1e-6 && capsule(p);  // frames that coincide (FR3's link1 and link2) draw no link
      if (!link.visible) continue;
      link.position.addVectors(a, b).multiplyScalar(0.5);
      link.quaternion.setFromUnitVectors(up, b.clone().sub(a).divideScalar(length));
      link.scale.set(1, length, 1);
    }
  }
}

class Viewer {
  constructor(scene) {
    this.scene = scene;
    this.pointCount = scene.points.length;
    this.steps = Math.max(1, ...scene.groups.flatMap((g) => g.trajectories.map((t) => t.steps)));
    this.step = 0;
    this.layout = 'overlay';
    this.playing = false;
    this.hovered = null;
    this.selectedGroup = 0;
    this.tooltipText = '';

    const canvas = $('dse-canvas');
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.world = new THREE.Scene();
    this.world.background = new THREE.Color('#f4f5f7');
    this.camera = new THREE.PerspectiveCamera(38, 1, 0.005, 200);
    this.camera.up.set(0, 0, 1);
    this.world.add(new THREE.HemisphereLight('#ffffff', '#8090a0', 2.2));
    const sun = new THREE.DirectionalLight('#ffffff', 1.6);
    sun.position.set(2, -3, 4);
    this.world.add(sun);

    // Sizes follow the robot: its reach at the first waypoint sets the links' radius.
    const first = scene.groups.find((g) => g.trajectories.length > 0)?.trajectories[0];
    let reach = 0;
    if (first) {
      const a = new THREE.Vector3();
      const b = new THREE.Vector3();
      for (let p = 0; p + 1 < this.pointCount; ++p) {
        a.fromArray(first.xyz, p * 3);
        b.fromArray(first.xyz, (p + 1) * 3);
        reach += a.distanceTo(b);
      }
    }
    this.reach = reach > 1e-6 ? reach : 1;
    this.radius = Math.max(0.002, 0.035 * this.reach);

    this.showMeshes = scene.meshes.length > 0;
    const meshes = { scene: scene.meshes, geometries: scene.meshes.map(meshGeometry), posed: scene.posed };
    this.groups = scene.groups.map((g, i) => new GroupView(g, i, this.pointCount, this.radius, meshes));
    for (const g of this.groups) this.world.add(g.node);
    this.bounds = this.groupBounds();
    this.floor = null;

    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = false;
    this.controls.addEventListener('change', () => this.render());
    this.raycaster = new THREE.Raycaster();

    this.buildPanel();
    this.applyLayout();
    this.setStep(0);
    if (this.groups.length) this.pick(0, 0);
    window.addEventListener('resize', () => this.resize());
    canvas.addEventListener('pointermove', (e) => this.hover(e.clientX, e.clientY));
    canvas.addEventListener('pointerleave', () => this.hover(null, null));
    canvas.addEventListener('click', (e) => {
      const hit = this.hit(e.clientX, e.clientY);
      if (hit) this.pick(hit.group, hit.trajectory);
    });
    window.addEventListener('keydown', (e) => {
      if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
      if (e.key === ' ') {
        e.preventDefault();
        this.playing ? this.pause() : this.play();
      } else if (e.key === 'ArrowRight') this.setStep(Math.min(this.steps - 1, this.step + 1));
      else if (e.key === 'ArrowLeft') this.setStep(Math.max(0, this.step - 1));
    });
    this.resize();
  }

  // Each group's box over every waypoint of every trajectory, in the group's own frame.
  groupBounds() {
    return this.groups.map((g) => {
      const box = new THREE.Box3();
      const v = new THREE.Vector3();
      for (const t of g.group.trajectories)
        for (let o = 0; o < t.xyz.length; o += 3) box.expandByPoint(v.set(t.xyz[o], t.xyz[o + 1], t.xyz[o + 2]));
      return box;
    });
  }

  buildPanel() {
    $('dse-title').textContent = this.scene.title || 'dse viewer';
    document.title = this.scene.title || 'dse viewer';
    const total = this.groups.reduce((n, g) => n + g.paths.length, 0);
    const meshes = this.scene.meshes.length;
    $('dse-robot').textContent = `${this.scene.robot} · ${this.pointCount} joint origins · ` +
      (meshes ? `${meshes} mesh${meshes > 1 ? 'es' : ''} · ` : '') + `${total} trajectories`;
    const meshBox = $('dse-meshes');
    $('dse-mesh-row').hidden = meshes === 0;
    meshBox.checked = this.showMeshes;
    meshBox.addEventListener('change', () => this.setMeshes(meshBox.checked));
    const notes = $('dse-notes');
    notes.hidden = this.scene.notes.length === 0;
    for (const [link, text] of this.scene.notes) {
      const item = document.createElement('li');
      item.textContent = `${link}: ${text}`;
      notes.append(item);
    }
    const time = $('dse-time');
    time.max = String(this.steps - 1);
    time.addEventListener('input', () => this.setStep(Number(time.value)));
    $('dse-play').addEventListener('click', () => (this.playing ? this.pause() : this.play()));
    const layout = $('dse-layout');
    layout.addEventListener('change', () => this.setLayout(layout.value));
    const picker = $('dse-group');
    const index = $('dse-index');
    this.groups.forEach((g, i) => picker.add(new Option(g.group.name, String(i))));
    picker.addEventListener('change', () => this.pick(Number(picker.value), this.groups[Number(picker.value)].picked));
    index.addEventListener('change', () => {
      const count = this.groups[this.selectedGroup].paths.length;  // a typed index out of range is clamped
      this.pick(this.selectedGroup, Math.min(count - 1, Math.max(0, Math.round(Number(index.value)) || 0)));
    });
    const legend = $('dse-legend');
    this.labels = this.groups.map((g, i) => {
      const item = document.createElement('li');
      const box = document.createElement('input');
      box.type = 'checkbox';
      box.checked = true;
      box.setAttribute('aria-label', 'show ' + g.group.name);
      box.addEventListener('change', () => {
        g.visible = box.checked;
        g.node.visible = box.checked;
        if (this.layout === 'side') this.applyLayout();  // the shown groups close ranks
        this.render();
      });
      const swatch = document.createElement('span');
      swatch.className = 'dse-swatch';
      swatch.style.background = '#' + g.color.getHexString();
      const name = document.createElement('span');
      name.textContent = `${g.group.name} (${g.paths.length})`;
      item.append(box, swatch, name);
      legend.append(item);
      const label = document.createElement('div');
      label.className = 'dse-label';
      label.style.color = '#' + g.color.getHexString();
      label.textContent = g.group.name;
      $('dse-labels').append(label);
      return label;
    });
    this.showPicked();
  }

  setLayout(layout) {
    if (layout !== 'overlay' && layout !== 'side') throw new Error(`layout '${layout}': overlay or side`);
    this.layout = layout;
    $('dse-layout').value = layout;
    this.applyLayout();
    this.render();
  }

  // Side by side: the groups in a row along the base's x axis, each its own arm, seen from the side
  // (-y: a serial arm's usual plane of motion, as dse's x-z path plots); overlaid: all at the base.
  // The camera frames whatever the layout spans.
  applyLayout() {
    const all = new THREE.Box3();
    for (const b of this.bounds) if (!b.isEmpty()) all.union(b);
    const size = all.isEmpty() ? new THREE.Vector3(1, 1, 1) : all.getSize(new THREE.Vector3());
    const spacing = Math.max(size.x + 0.15 * this.reach, 0.45 * this.reach);
    const shown = this.groups.filter((g) => g.visible);
    shown.forEach((g, i) => {
      const x = this.layout === 'side' ? (i - (shown.length - 1) / 2) * spacing : 0;
      g.node.position.set(x, 0, 0);
    });
    const span = new THREE.Box3();
    this.groups.forEach((g, i) => {
      if (g.visible && !this.bounds[i].isEmpty()) span.union(this.bounds[i].clone().translate(g.node.position));
    });
    if (span.isEmpty()) span.set(new THREE.Vector3(-0.5, -0.5, 0), new THREE.Vector3(0.5, 0.5, 1));
    const center = span.getCenter(new THREE.Vector3());
    const sphere = span.getBoundingSphere(new THREE.Sphere());
    const direction = (this.layout === 'side' ? new THREE.Vector3(0.15, -1.0, 0.4) : new THREE.Vector3(0.75, -1.0, 0.6))
      .normalize();
    // The distance at which the box fits the part of the canvas right of the panel: its extent across
    // and up the view, each against its half field of view, plus its depth towards the camera.
    const right = new THREE.Vector3().crossVectors(direction, this.camera.up).negate().normalize();
    const up = new THREE.Vector3().crossVectors(right, direction).negate().normalize();
    let across = 0;
    let upward = 0;
    let depth = 0;
    for (let k = 0; k < 8; ++k) {
      const corner = new THREE.Vector3(k & 1 ? span.max.x : span.min.x, k & 2 ? span.max.y : span.min.y,
        k & 4 ? span.max.z : span.min.z).sub(center);
      across = Math.max(across, Math.abs(corner.dot(right)));
      upward = Math.max(upward, Math.abs(corner.dot(up)));
      depth = Math.max(depth, corner.dot(direction));
    }
    const w = window.innerWidth;
    const h = window.innerHeight;
    const usable = w > 2 * PANEL_WIDTH ? w - PANEL_WIDTH : w;
    const tanV = Math.tan(THREE.MathUtils.degToRad(this.camera.fov) / 2);
    const tanH = (tanV * usable) / h;
    const distance = Math.max(across / tanH, upward / tanV, 0.2 * this.reach) * 1.08 + depth;
    this.controls.target.copy(center);
    this.camera.position.copy(center).addScaledVector(direction, distance);
    this.camera.near = distance / 100;
    this.camera.far = distance * 10;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.raycaster.params.Line2 = { threshold: 4 };  // pixels beyond a path's width that still hover it
    if (this.floor) this.world.remove(this.floor);
    const extent = Math.max(span.max.x - span.min.x, span.max.y - span.min.y) * 1.3;
    const cell = 10 ** Math.floor(Math.log10(Math.max(extent, 1e-3) / 4));
    const cells = Math.max(2, Math.ceil(extent / cell / 2) * 2);
    this.floor = new THREE.GridHelper(cells * cell, cells, '#b8bcc4', '#d8dbe0');
    this.floor.rotation.x = Math.PI / 2;
    this.floor.position.set(sphere.center.x, sphere.center.y, 0);
    this.world.add(this.floor);
  }

  setStep(step) {
    if (!Number.isInteger(step) || step < 0 || step >= this.steps)
      throw new Error(`step ${step}: not in [0, ${this.steps - 1}]`);
    this.step = step;
    for (const g of this.groups) g.setStep(step);
    $('dse-time').value = String(step);
    $('dse-step').textContent = `${step + 1} / ${this.steps}`;
    this.render();
  }

  // Draws the links that have meshes as their meshes (true) or every link as a capsule (false).
  setMeshes(shown) {
    this.showMeshes = Boolean(shown) && this.scene.meshes.length > 0;
    $('dse-meshes').checked = this.showMeshes;
    for (const g of this.groups) {
      g.showMeshes = this.showMeshes;
      g.setStep(this.step);
    }
    this.render();
  }

  pick(group, index) {
    const g = this.groups[group];
    if (!g) throw new Error(`group ${group}: the scene has ${this.groups.length}`);
    if (!Number.isInteger(index) || index < 0 || index >= g.paths.length)
      throw new Error(`trajectory ${index} of group '${g.group.name}': it has ${g.paths.length}`);
    this.selectedGroup = group;
    g.picked = index;
    this.groups.forEach((h, i) => {
      h.styleArm(i === group);
      h.stylePaths(-1);
      h.setStep(this.step);
    });
    $('dse-group').value = String(group);
    const input = $('dse-index');
    input.max = String(g.paths.length - 1);
    input.value = String(index);
    this.showPicked();
    this.render();
  }

  showPicked() {
    const g = this.groups[this.selectedGroup];
    if (!g) return;
    $('dse-count').textContent = `of ${g.paths.length}`;
    const t = g.group.trajectories[g.picked];
    $('dse-picked').textContent = t ? describe(g.group, t) : '';
  }

  play() {
    if (this.playing) return;
    this.playing = true;
    $('dse-play').textContent = 'pause';
    let last = performance.now();
    let position = this.step;
    const tick = (now) => {
      if (!this.playing) return;
      position += ((now - last) / 1000) * (this.steps / SECONDS_PER_PASS);
      last = now;
      if (position >= this.steps) position = 0;
      const step = Math.floor(position);
      if (step !== this.step) this.setStep(step);
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  pause() {
    this.playing = false;
    $('dse-play').textContent = 'play';
  }

  hit(x, y) {
    if (x === null) return null;
    const rect = this.renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((x - rect.left) / rect.width) * 2 - 1, -((y - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(ndc, this.camera);
    const lines = this.groups.filter((g) => g.visible).flatMap((g) => g.paths);
    const hits = this.raycaster.intersectObjects(lines, false);
    if (!hits.length) return null;
    // The path nearest the pointer, not the one nearest the camera: paths cross on the screen.
    const off = (h) => h.point.distanceTo(h.pointOnLine);
    return hits.reduce((a, b) => (off(b) < off(a) ? b : a)).object.userData;
  }

  hover(x, y) {
    const hit = this.hit(x, y);
    const tip = $('dse-tooltip');
    this.hovered = hit;
    this.groups.forEach((g, i) => g.stylePaths(hit && hit.group === i ? hit.trajectory : -1));
    if (!hit) {
      tip.hidden = true;
      this.tooltipText = '';
    } else {
      const group = this.scene.groups[hit.group];
      this.tooltipText = describe(group, group.trajectories[hit.trajectory]);
      tip.textContent = this.tooltipText;
      tip.style.left = `${x + 14}px`;
      tip.style.top = `${y + 12}px`;
      tip.hidden = false;
    }
    this.render();
  }

  // Mesh i of a group's arm as drawn: its world position, orientation (x, y, z, w) and scale.
  meshPose(group, i) {
    const mesh = this.groups[group].arm.meshes[i];
    if (!mesh) throw new Error(`mesh ${i}: the scene has ${this.scene.meshes.length}`);
    mesh.updateWorldMatrix(true, false);
    const position = new THREE.Vector3();
    const quaternion = new THREE.Quaternion();
    const scale = new THREE.Vector3();
    mesh.matrixWorld.decompose(position, quaternion, scale);
    return { position: position.toArray(), quaternion: quaternion.toArray(), scale: scale.toArray(),
      visible: this.groups[group].visible && mesh.parent.visible };
  }

  screenPoint(group, index, step) {
    const g = this.groups[group];
    const t = g.group.trajectories[index];
    const v = g.point(t, step, this.pointCount - 1, new THREE.Vector3()).add(g.node.position);
    v.project(this.camera);
    const rect = this.renderer.domElement.getBoundingClientRect();
    return { x: rect.left + ((v.x + 1) / 2) * rect.width, y: rect.top + ((1 - v.y) / 2) * rect.height };
  }

  resize() {
    const w = window.innerWidth;
    const h = window.innerHeight;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    // Shift the picture right by half the panel, when the window is wide enough to spare it.
    const shift = w > 2 * PANEL_WIDTH ? PANEL_WIDTH / 2 : 0;
    this.camera.setViewOffset(w, h, -shift, 0, w, h);
    this.camera.updateProjectionMatrix();
    for (const g of this.groups) for (const line of g.paths) line.material.resolution.set(w, h);
    this.render();
  }

  render() {
    this.renderer.render(this.world, this.camera);
    const rect = this.renderer.domElement.getBoundingClientRect();
    this.groups.forEach((g, i) => {
      const label = this.labels?.[i];
      if (!label) return;
      const box = this.bounds[i];
      label.hidden = this.layout !== 'side' || !g.visible || box.isEmpty();
      if (label.hidden) return;
      const top = new THREE.Vector3((box.min.x + box.max.x) / 2, (box.min.y + box.max.y) / 2, box.max.z)
        .add(g.node.position);
      top.z += 0.08 * this.reach;
      top.project(this.camera);
      label.style.left = `${rect.left + ((top.x + 1) / 2) * rect.width}px`;
      label.style.top = `${rect.top + ((1 - top.y) / 2) * rect.height}px`;
    });
  }

  stats() {
    const visible = this.groups.filter((g) => g.visible);
    return {
      groups: this.groups.length,
      trajectories: this.groups.reduce((n, g) => n + g.group.trajectories.length, 0),
      paths: visible.reduce((n, g) => n + g.paths.filter((l) => l.visible).length, 0),
      arms: visible.length,
      pointsPerStep: this.pointCount,
      steps: this.steps,
      step: this.step,
      layout: this.layout,
      playing: this.playing,
      picked: { group: this.selectedGroup, index: this.groups[this.selectedGroup]?.picked ?? -1 },
      // The scene's meshes, the mesh objects drawn (each shown group's arm draws every mesh) and
      // their triangles, the notes on links not drawn as meshes.
      meshes: this.scene.meshes.length,
      meshesDrawn: visible.reduce((n, g) => n + g.arm.meshes.filter((m) => m.parent.visible).length, 0),
      meshTriangles: this.scene.meshes.reduce((n, m) => n + m.triangleCount, 0),
      capsulesDrawn: visible.reduce((n, g) => n + g.arm.links.filter((l) => l.visible).length, 0),
      notes: this.scene.notes.map(([link, text]) => `${link}: ${text}`),
      webgl2: this.renderer.capabilities.isWebGL2,
    };
  }
}

// A trajectory as the panel and the tooltip show it: group, label and the caller's figures.
function describe(group, t) {
  const lines = [`${group.name} · ${t.label}`];
  for (const [name, value] of t.figures) lines.push(`${name}: ${formatFigure(value)}`);
  return lines.join('\n');
}

function formatFigure(value) {
  const a = Math.abs(value);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return value.toExponential(3);
  return value.toPrecision(4).replace(/(\.\d*?)0+$/, '$1').replace(/\.$/, '');
}

try {
  const viewer = new Viewer(readScene());
  window.dseView = {
    ready: true,
    stats: () => viewer.stats(),
    setStep: (k) => viewer.setStep(k),
    setLayout: (l) => viewer.setLayout(l),
    pick: (g, i) => viewer.pick(g, i),
    play: () => viewer.play(),
    pause: () => viewer.pause(),
    setMeshes: (shown) => viewer.setMeshes(shown),
    meshPose: (g, i) => viewer.meshPose(g, i),
    screenPoint: (g, i, k) => viewer.screenPoint(g, i, k),
    tooltip: () => viewer.tooltipText,
  };
} catch (e) {
  showMessage('dse viewer: ' + e.message);
  window.dseView = { ready: false, error: e.message };
  console.error('dse viewer:', e);
}
