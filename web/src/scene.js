// The cell in 3D (three.js). Each robot is drawn from the model its device describes
// (device.model): one object per joint frame at q = 0 relative to its parent, a child object
// that carries the joint's motion, the catalog's bodies on the links they move with. Joint
// positions come from device.status; the page only applies each joint's transform
// (a rotation about, or a translation along, its axis), never kinematics of its own.
// The cell frame is z up, in metres; poses are {xyz, rpy} with R = Rz(yaw) Ry(pitch) Rx(roll).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const TRAIL_POINTS = 20000;

export function applyPose(obj, pose) {
  const p = (pose && pose.xyz) || [0, 0, 0];
  const r = (pose && pose.rpy) || [0, 0, 0];
  obj.position.set(p[0], p[1], p[2]);
  obj.rotation.set(r[0], r[1], r[2], "ZYX");
}

function label(text, color = "#1d2733") {
  const canvas = document.createElement("canvas");
  const ctx = canvas.getContext("2d");
  const font = "28px system-ui, sans-serif";
  ctx.font = font;
  canvas.width = Math.ceil(ctx.measureText(text).width) + 8;
  canvas.height = 36;
  ctx.font = font;
  ctx.fillStyle = color;
  ctx.fillText(text, 4, 28);
  const sprite = new THREE.Sprite(
    new THREE.SpriteMaterial({ map: new THREE.CanvasTexture(canvas), depthTest: false, transparent: true }),
  );
  sprite.scale.set(canvas.width / 600, canvas.height / 600, 1);
  sprite.center.set(0, 0);
  return sprite;
}

// One robot: its base group in the cell, joint objects, platform and tool frames.
class RobotView {
  constructor(name, model, palette) {
    this.name = name;
    this.model = model;
    this.root = new THREE.Group();
    this.root.name = name;
    applyPose(this.root, model.base);
    this.joints = [];
    for (const j of model.joints) {
      const parent = j.parent < 0 ? this.root : this.joints[j.parent].motion;
      const frame = new THREE.Object3D();
      applyPose(frame, j.origin);
      const motion = new THREE.Object3D();
      motion.name = `${name}/${j.name}`;
      frame.add(motion);
      parent.add(frame);
      this.joints.push({ name: j.name, type: j.type, axis: new THREE.Vector3(...j.axis).normalize(), motion });
    }
    const at = (parent) =>
      parent === "platform" ? this.platform : parent < 0 ? this.root : this.joints[parent].motion;
    if (model.platform) {
      this.platform = new THREE.Object3D();
      applyPose(this.platform, model.platform.origin);
      at(model.platform.parent).add(this.platform);
    }
    this.tool = new THREE.Object3D();
    this.tool.name = `${name}/tool`;
    if (model.tool) {
      applyPose(this.tool, model.tool.origin);
      at(model.tool.parent).add(this.tool);
    } else {
      this.root.add(this.tool);
    }
    this.tool.add(new THREE.AxesHelper(0.06));
    model.visuals.forEach((v, i) => {
      let geometry;
      if (v.shape === "box") {
        geometry = new THREE.BoxGeometry(v.size[0], v.size[1], v.size[2]);
      } else {
        geometry = new THREE.CylinderGeometry(v.radius, v.radius, v.length, 24);
        geometry.rotateX(Math.PI / 2);  // three's cylinders run along y, the catalog's along z
      }
      const moving = v.link !== -1;
      const mesh = new THREE.Mesh(geometry, moving ? palette[i % palette.length] : palette.base);
      applyPose(mesh, v.origin);
      at(v.link).add(mesh);
    });
    const tag = label(name);
    tag.position.set(0, 0, 0.05);
    this.root.add(tag);
  }

  // Joint positions as the device's status reports them.
  positionsOf(status) {
    if (this.model.positions === "all_joints") return (status.all_joints || []).map((j) => j.q);
    return status.q || [];
  }

  apply(q) {
    if (q.length !== this.joints.length) return false;
    this.joints.forEach((j, i) => {
      if (j.type === "prismatic") j.motion.position.copy(j.axis).multiplyScalar(q[i]);
      else j.motion.quaternion.setFromAxisAngle(j.axis, q[i]);
    });
    return true;
  }

  // What the scene's objects hold now, read back from them (for tests and the device cards).
  applied() {
    return this.joints.map((j) => {
      if (j.type === "prismatic") return j.motion.position.dot(j.axis);
      const q = j.motion.quaternion;
      return 2 * Math.atan2(q.x * j.axis.x + q.y * j.axis.y + q.z * j.axis.z, q.w);
    });
  }
}

export class CellScene {
  constructor(container, note) {
    this.container = container;
    this.robots = new Map();
    this.frames = 0;
    this.dirty = true;
    try {
      this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    } catch (e) {
      note.textContent = `The 3D view needs WebGL, which this browser does not offer (${e.message}).`;
      this.renderer = null;
      return;
    }
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    container.append(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xf0f3f7);
    this.camera = new THREE.PerspectiveCamera(45, 16 / 9, 0.01, 100);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(2.6, -2.4, 2.2);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.target.set(0.9, 0.3, 0.4);
    this.controls.addEventListener("change", () => (this.dirty = true));
    this.controls.update();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8899aa, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(2, -3, 5);
    this.scene.add(sun);
    const grid = new THREE.GridHelper(4, 20, 0x9aa6b2, 0xd0d6de);
    grid.rotateX(Math.PI / 2);  // into the floor, the cell's xy plane
    grid.position.set(1, 0.3, 0);
    this.scene.add(grid);
    this.scene.add(new THREE.AxesHelper(0.25));
    this.cellGroup = new THREE.Group();
    this.scene.add(this.cellGroup);
    this.palette = Object.assign(
      [0x3d7bd9, 0xe08a2c, 0x4aa36c, 0x9a5fd0, 0xd04f5f, 0x2aa8b8].map(
        (c) => new THREE.MeshStandardMaterial({ color: c, roughness: 0.55, metalness: 0.1 }),
      ),
      { base: new THREE.MeshStandardMaterial({ color: 0x5b6572, roughness: 0.7 }) },
    );
    const trail = new THREE.BufferGeometry();
    trail.setAttribute("position", new THREE.BufferAttribute(new Float32Array(TRAIL_POINTS * 3), 3));
    trail.setDrawRange(0, 0);
    this.trail = { geometry: trail, count: 0, device: null };
    const line = new THREE.Line(trail, new THREE.LineBasicMaterial({ color: 0xb3261e }));
    line.frustumCulled = false;
    this.scene.add(line);
    new ResizeObserver(() => this.resize()).observe(container);
    this.resize();
    const loop = () => {
      if (this.dirty) this.render();
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }

  get available() {
    return this.renderer !== null;
  }

  resize() {
    if (!this.renderer) return;
    // The container has its own size (a 16:9 box in the style sheet); the canvas fills it, so
    // resizing the drawing buffer never changes what is observed.
    const w = Math.max(this.container.clientWidth, 100);
    const h = Math.max(this.container.clientHeight, 56);
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  render() {
    this.dirty = false;
    this.renderer.render(this.scene, this.camera);
    this.frames += 1;
  }

  // The cell: its named frames, and one robot per device that describes a model.
  setCell(frames, models) {
    if (!this.renderer) return;
    this.scene.remove(this.cellGroup);
    this.cellGroup = new THREE.Group();
    this.scene.add(this.cellGroup);
    this.robots.clear();
    for (const [name, pose] of Object.entries(frames || {})) {
      const f = new THREE.Group();
      f.name = `frame ${name}`;
      applyPose(f, pose);
      f.add(new THREE.AxesHelper(0.08));
      const tag = label(name, "#6b7785");
      tag.scale.multiplyScalar(0.6);
      f.add(tag);
      this.cellGroup.add(f);
    }
    for (const [name, model] of models) {
      const robot = new RobotView(name, model, this.palette);
      this.robots.set(name, robot);
      this.cellGroup.add(robot.root);
    }
    this.clearTrail();
    this.dirty = true;
  }

  // A device's status: its joints, and while it mills, the tool's path as a line.
  update(device, status) {
    const robot = this.robots.get(device);
    if (!robot || !status) return;
    if (robot.apply(robot.positionsOf(status))) this.dirty = true;
    if (status.running === "mill_path" && status.tool) {
      if (this.trail.device !== device) this.clearTrail(device);
      this.extendTrail(status.tool.xyz);
    }
  }

  clearTrail(device = null) {
    this.trail.count = 0;
    this.trail.device = device;
    this.trail.geometry.setDrawRange(0, 0);
    this.dirty = true;
  }

  extendTrail(xyz) {
    const t = this.trail;
    if (t.count >= TRAIL_POINTS) return;
    t.geometry.attributes.position.setXYZ(t.count, xyz[0], xyz[1], xyz[2]);
    t.count += 1;
    t.geometry.attributes.position.needsUpdate = true;
    t.geometry.setDrawRange(0, t.count);
    t.geometry.computeBoundingSphere();
    this.dirty = true;
  }

  // Renders continuously for `ms` and returns frames per second (a figure, not a check).
  measure(ms) {
    return new Promise((resolve) => {
      const start = performance.now();
      let n = 0;
      const step = () => {
        this.render();
        n += 1;
        if (performance.now() - start < ms) requestAnimationFrame(step);
        else resolve((n * 1000) / (performance.now() - start));
      };
      requestAnimationFrame(step);
    });
  }

  // The test hook's view: what the scene's objects hold.
  snapshot() {
    const out = {};
    for (const [name, r] of this.robots) {
      r.root.updateMatrixWorld(true);
      const tool = new THREE.Vector3().setFromMatrixPosition(r.tool.matrixWorld);
      out[name] = { joints: r.applied(), names: r.joints.map((j) => j.name), tool: tool.toArray() };
    }
    return { robots: out, frames: this.frames, trail: this.trail.count };
  }
}
