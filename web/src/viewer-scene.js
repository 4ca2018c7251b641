// The viewer's 3D view (three.js): the skinned hand, coloured by segment (red where a
// segment touches an object), the objects at their poses (green while held), each
// contact's point and the object's normal there; orbit controls.

import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { contactLabel, meshVertices } from "./viewer-data.js";

export const SKIN = new THREE.Color(0.86, 0.7, 0.6);
export const TOUCHING = new THREE.Color(0.9, 0.05, 0.05);
const OBJECT = new THREE.Color(0.45, 0.55, 0.75);
const HELD = new THREE.Color(0.35, 0.75, 0.45);
const NORMAL_LENGTH = 0.02; // metres

function indexedGeometry(vertices, faces) {
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(vertices.flat()), 3));
  geometry.setIndex(faces.flat());
  geometry.computeVertexNormals();
  return geometry;
}

export class HandView {
  constructor(canvas) {
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0.95, 0.95, 0.96);
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.005, 10);
    this.camera.position.set(0.12, 0.1, 0.3);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.addEventListener("change", () => this.render());
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8090a0, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(0.3, 0.6, 0.5);
    this.scene.add(sun);
    this.markers = new THREE.Group();
    this.dot = new THREE.SphereGeometry(0.0018, 12, 8);
    this.dotMaterial = new THREE.MeshBasicMaterial({ color: 0xffc400, depthTest: false });
    this.scene.add(this.markers);
    this.hand = null;
    this.objects = new Map();
    this.framed = false;
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
  }

  resize() {
    const canvas = this.renderer.domElement;
    const { clientWidth: w, clientHeight: h } = canvas;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  /** The hand's skin (`GET /v1/hands/{id}?include_mesh=true`'s `mesh`). */
  setHand(skin) {
    if (this.hand) this.scene.remove(this.hand.mesh);
    const geometry = indexedGeometry(skin.vertices, skin.faces);
    const colours = new Float32Array(3 * skin.vertices.length);
    geometry.setAttribute("color", new THREE.BufferAttribute(colours, 3));
    // both sides: a strongly bent knuckle folds its inner skin over (triangles turn
    // their backs), which would otherwise show as holes
    const material = new THREE.MeshStandardMaterial({
      vertexColors: true, roughness: 0.65, side: THREE.DoubleSide,
    });
    const mesh = new THREE.Mesh(geometry, material);
    this.scene.add(mesh);
    this.hand = { mesh, labels: skin.labels, vertexLabels: skin.vertex_labels };
    this.colour(new Set());
  }

  /** The objects' meshes by id (`{vertices, faces}`). */
  setObjects(meshes) {
    for (const { mesh } of this.objects.values()) this.scene.remove(mesh);
    this.objects.clear();
    for (const [id, m] of Object.entries(meshes)) {
      const material = new THREE.MeshStandardMaterial({
        color: OBJECT, transparent: true, opacity: 0.55, roughness: 0.5, depthWrite: false,
      });
      const mesh = new THREE.Mesh(indexedGeometry(m.vertices, m.faces), material);
      mesh.matrixAutoUpdate = false;
      mesh.renderOrder = 1; // after the hand: the hand shows through
      this.scene.add(mesh);
      this.objects.set(id, { mesh, material });
    }
  }

  colour(touching) {
    const { mesh, labels, vertexLabels } = this.hand;
    const colours = mesh.geometry.getAttribute("color");
    for (let v = 0; v < vertexLabels.length; v += 1) {
      const c = touching.has(labels[vertexLabels[v]]) ? TOUCHING : SKIN;
      colours.setXYZ(v, c.r, c.g, c.b);
    }
    colours.needsUpdate = true;
  }

  /** Draw one result: the skinned hand, object poses, contacts. */
  show(result) {
    if (this.hand) {
      const positions = meshVertices(result.mesh);
      this.hand.mesh.visible = positions !== null;
      if (positions) {
        const attribute = this.hand.mesh.geometry.getAttribute("position");
        attribute.array.set(positions);
        attribute.needsUpdate = true;
        this.hand.mesh.geometry.computeVertexNormals();
        this.hand.mesh.geometry.computeBoundingSphere();
        this.colour(new Set((result.contacts || []).map(contactLabel)));
      }
    }
    for (const state of result.objects || []) {
      const object = this.objects.get(state.object_id);
      if (!object) continue;
      const { position: p, orientation: q } = state.pose;
      object.mesh.matrix.compose(new THREE.Vector3(...p), new THREE.Quaternion(...q),
        new THREE.Vector3(1, 1, 1));
      object.material.color.copy(state.held ? HELD : OBJECT);
    }
    this.markContacts(result.contacts || []);
    if (!this.framed && this.hand && this.hand.mesh.visible) this.frame();
    this.render();
  }

  markContacts(contacts) {
    for (const child of [...this.markers.children]) {
      this.markers.remove(child);
      if (child.isArrowHelper) child.dispose(); // its materials; the dots share theirs
    }
    for (const c of contacts) {
      const point = new THREE.Vector3(...c.point);
      const marker = new THREE.Mesh(this.dot, this.dotMaterial);
      marker.position.copy(point);
      marker.renderOrder = 2;
      this.markers.add(marker);
      const arrow = new THREE.ArrowHelper(new THREE.Vector3(...c.normal).normalize(), point,
        NORMAL_LENGTH, 0x0090d0, 0.006, 0.003);
      arrow.renderOrder = 2;
      this.markers.add(arrow);
    }
  }

  /** Point the camera at the hand (and where the objects are). */
  frame() {
    this.scene.updateMatrixWorld(true);
    const box = new THREE.Box3().setFromObject(this.hand.mesh);
    for (const { mesh } of this.objects.values()) {
      box.expandByPoint(new THREE.Vector3().setFromMatrixPosition(mesh.matrixWorld));
    }
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    if (!Number.isFinite(sphere.radius) || sphere.radius <= 0) return;
    const distance = sphere.radius / Math.sin(THREE.MathUtils.degToRad(this.camera.fov / 2));
    const direction = new THREE.Vector3(0.5, -0.15, 1).normalize();
    this.controls.target.copy(sphere.center);
    this.camera.position.copy(sphere.center).addScaledVector(direction, 0.8 * distance);
    this.controls.update();
    this.framed = true;
  }

  /** Where a world point `[x, y, z]` is drawn: CSS pixels from the canvas's top left. */
  project(point) {
    const p = new THREE.Vector3(...point).project(this.camera);
    const { clientWidth: w, clientHeight: h } = this.renderer.domElement;
    return [((p.x + 1) / 2) * w, ((1 - p.y) / 2) * h];
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }
}
