#!/usr/bin/env node
// The animation tracks of many glTF/GLB files as three.js's GLTFLoader (with its
// MeshoptDecoder) decodes them, in one process: the benchmarks' evaluator reads every tool's
// output through it, independently of quatanim's reader.
//
//   node tools/three_tracks.mjs FILE...
//
// Output: one JSON line per file: {"file", "clips": [{"name", "tracks": [{"node",
// "nodeName", "property", "interpolation", "times", "values"}]}], "rest": {"<node>":
// {"name", "quaternion", "position", "scale"}}} where `node` is the glTF node index,
// `nodeName` its name in the file (null if unnamed) and `rest` every animated node's value
// as loaded (before any clip plays). Or {"file", "error"}.
'use strict';
import * as THREE from 'three';
import { load, nodeIndex } from './three_load.mjs';

function interpolation(track) {
  const mode = track.getInterpolation();
  if (mode === THREE.InterpolateDiscrete) return 'STEP';
  if (mode === THREE.InterpolateLinear) return 'LINEAR';
  return 'CUBICSPLINE';
}

async function describe(file) {
  const gltf = await load(file);
  const root = gltf.scene || gltf.scenes[0];
  const json = gltf.parser.json;
  const rest = {};
  const clips = gltf.animations.map((clip) => ({
    name: clip.name,
    tracks: clip.tracks.map((track) => {
      const parsed = THREE.PropertyBinding.parseTrackName(track.name);
      const object = THREE.PropertyBinding.findNode(root, parsed.nodeName);
      const node = object ? nodeIndex(gltf, object) : null;
      const nodeName = node !== null && json.nodes[node].name !== undefined ? json.nodes[node].name : null;
      if (object && node !== null && !(node in rest)) {
        rest[node] = {
          name: nodeName,
          quaternion: object.quaternion.toArray(),
          position: object.position.toArray(),
          scale: object.scale.toArray(),
        };
      }
      return {
        node,
        nodeName,
        property: parsed.propertyName,
        interpolation: interpolation(track),
        times: Array.from(track.times),
        values: Array.from(track.values),
      };
    }),
  }));
  // Nodes with a name that no clip animates: their rest values (a tool may have dropped
  // a constant track: the node then keeps its own value).
  (json.nodes || []).forEach((n, i) => {
    if (i in rest) return;
    const object = gltf.parser.associations && [...gltf.parser.associations.entries()].find(
      ([, a]) => a && a.nodes === i && !a.meshes && !a.primitives);
    if (object) {
      const o = object[0];
      rest[i] = {
        name: n.name !== undefined ? n.name : null,
        quaternion: o.quaternion.toArray(),
        position: o.position.toArray(),
        scale: o.scale.toArray(),
      };
    }
  });
  return { file, clips, rest };
}

async function main() {
  for (const file of process.argv.slice(2)) {
    let line;
    try {
      line = await describe(file);
    } catch (err) {
      line = { file, error: String(err && err.message ? err.message : err) };
    }
    process.stdout.write(JSON.stringify(line) + '\n');
  }
}

main().catch((err) => {
  console.error(String(err && err.stack ? err.stack : err));
  process.exit(1);
});
