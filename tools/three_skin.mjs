#!/usr/bin/env node
// Load a glTF/GLB with three.js's GLTFLoader, as a web page would, play its animations with
// an AnimationMixer and print where three.js puts every vertex of every skinned mesh, as one
// JSON document on stdout.
//
//   echo '{"times": [0, 0.1, ...], "clips": ["Walk"]}' | node tools/three_skin.mjs FILE
//
// stdin: the times (s) to pose each clip at, and optionally the clips (by name; default all).
// Output: {"meshes": [{"node", "primitive", "vertices", "bones"}], "clips": [{"name",
// "duration", "poses": [{"time", "positions", "bones"}]}]}. `node` is the glTF node of the
// skinned mesh, `primitive` its index in the glTF mesh and `bones` the glTF nodes of its
// skeleton's bones; a pose's `positions` are the world positions of every vertex of every
// mesh (in the order of "meshes"), x y z per vertex, and its `bones` the world matrices of
// every mesh's bones (16 numbers each, column-major as three keeps them), both as base64
// strings of little-endian float64. Each position is three's own skinning on the CPU: after the
// mixer poses the bones at the time and the scene's world matrices are updated,
// SkinnedMesh.getVertexPosition (morph targets, then applyBoneTransform: the bones' world
// matrices times their inverses, blended by the skin weights three normalized on load)
// then the mesh's world matrix. Textures are stubbed (no image decoding in node).
'use strict';
import fs from 'fs';
import * as THREE from 'three';
import { load, nodeIndex } from './three_load.mjs';

function skinnedMeshes(gltf, root) {
  const out = [];
  root.traverse((object) => {
    if (!object.isSkinnedMesh) return;
    const assoc = gltf.parser.associations.get(object) || {};
    // A glTF mesh of one primitive is the node's object itself; of several, children.
    const node = assoc.nodes ?? nodeIndex(gltf, object.parent);
    out.push({ object, node, primitive: assoc.primitives ?? 0 });
  });
  out.sort((a, b) => a.node - b.node || a.primitive - b.primitive);
  return out;
}

function positionsOf(meshes) {
  const total = meshes.reduce((n, m) => n + m.object.geometry.attributes.position.count, 0);
  const out = new Float64Array(3 * total);
  const v = new THREE.Vector3();
  let k = 0;
  for (const { object } of meshes) {
    const count = object.geometry.attributes.position.count;
    for (let i = 0; i < count; i++) {
      object.getVertexPosition(i, v);
      v.applyMatrix4(object.matrixWorld);
      out[k++] = v.x;
      out[k++] = v.y;
      out[k++] = v.z;
    }
  }
  return Buffer.from(out.buffer).toString('base64');
}

function bonesOf(meshes) {
  const all = [];
  for (const { object } of meshes) {
    for (const bone of object.skeleton.bones) all.push(...bone.matrixWorld.elements);
  }
  return Buffer.from(new Float64Array(all).buffer).toString('base64');
}

function nodeOf(gltf, object) {
  const assoc = gltf.parser.associations.get(object);
  return assoc && assoc.nodes !== undefined ? assoc.nodes : null;
}

async function main() {
  const file = process.argv[2];
  const request = JSON.parse(fs.readFileSync(0, 'utf8'));
  const gltf = await load(file);
  const root = gltf.scene || gltf.scenes[0];
  const meshes = skinnedMeshes(gltf, root);
  const wanted = request.clips ? new Set(request.clips) : null;
  const clips = [];
  for (const clip of gltf.animations) {
    if (wanted && !wanted.has(clip.name)) continue;
    const mixer = new THREE.AnimationMixer(root);
    const action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    const poses = [];
    for (const t of request.times) {
      // Afresh for every time: a LoopOnce action that reached its end stays paused there.
      action.reset().play();
      mixer.setTime(Math.min(t, clip.duration));
      root.updateMatrixWorld(true);
      for (const { object } of meshes) object.skeleton.update();
      poses.push({ time: t, positions: positionsOf(meshes), bones: bonesOf(meshes) });
    }
    mixer.stopAllAction();
    mixer.uncacheRoot(root);
    clips.push({ name: clip.name, duration: clip.duration, poses });
  }
  const described = meshes.map((m) => ({
    node: m.node,
    primitive: m.primitive,
    vertices: m.object.geometry.attributes.position.count,
    bones: m.object.skeleton.bones.map((bone) => nodeOf(gltf, bone)),
  }));
  process.stdout.write(JSON.stringify({ meshes: described, clips }) + '\n');
}

main().catch((err) => {
  console.error(String(err && err.stack ? err.stack : err));
  process.exit(1);
});
