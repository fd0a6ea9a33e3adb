#!/usr/bin/env node
// Load a glTF/GLB with three.js's GLTFLoader and MeshoptDecoder, as a web page would, and
// print its animations as three.js sees them, as one JSON document on stdout.
//
//   node tools/three_play.mjs FILE            the decoded tracks of every clip
//   node tools/three_play.mjs FILE --play -   ... and every clip played by an AnimationMixer
//                                             at the times read from stdin (a JSON array, s)
//
// Output: {"clips": [{"name", "duration", "tracks": [{"name", "node", "property",
// "interpolation", "times", "values", "valueSize"}], "play": [{"time", "nodes": [{"node",
// "property", "value"}]}]}]}. `node` is the glTF node index the track animates (the node
// whose mesh it is, for morph weights); values are the floats three.js holds (normalized
// integers already scaled). Textures are stubbed (no image decoding in node); nothing else is.
'use strict';
import fs from 'fs';
import * as THREE from 'three';
import { load, nodeIndex } from './three_load.mjs';

function readStdin() {
  return fs.readFileSync(0, 'utf8');
}

function trackInterpolation(track) {
  const mode = track.getInterpolation();
  if (mode === THREE.InterpolateDiscrete) return 'STEP';
  if (mode === THREE.InterpolateLinear) return 'LINEAR';
  return 'CUBICSPLINE'; // GLTFLoader's own cubic interpolants (InterpolateSmooth is not used)
}

function valueOf(object, property) {
  const v = object[property];
  if (property === 'morphTargetInfluences') return Array.from(v);
  return v.toArray();
}

async function main() {
  const args = process.argv.slice(2);
  const file = args[0];
  const play = args[1] === '--play';
  const times = play ? JSON.parse(readStdin()) : [];
  const gltf = await load(file);
  const root = gltf.scene || gltf.scenes[0];
  const clips = [];
  for (const clip of gltf.animations) {
    const tracks = [];
    const bound = [];
    for (const track of clip.tracks) {
      const parsed = THREE.PropertyBinding.parseTrackName(track.name);
      const object = THREE.PropertyBinding.findNode(root, parsed.nodeName);
      const node = object ? nodeIndex(gltf, object) : null;
      tracks.push({
        name: track.name,
        node,
        property: parsed.propertyName,
        interpolation: trackInterpolation(track),
        times: Array.from(track.times),
        values: Array.from(track.values),
        valueSize: track.getValueSize(),
      });
      if (object) bound.push({ object, node, property: parsed.propertyName });
    }
    const played = [];
    if (play) {
      const mixer = new THREE.AnimationMixer(root);
      const action = mixer.clipAction(clip);
      action.setLoop(THREE.LoopOnce, 1);
      action.clampWhenFinished = true;
      for (const t of times) {
        // Afresh for every time: a LoopOnce action that reached its end stays paused there.
        action.reset().play();
        mixer.setTime(Math.min(t, clip.duration));
        played.push({
          time: t,
          nodes: bound.map((b) => ({ node: b.node, property: b.property, value: valueOf(b.object, b.property) })),
        });
      }
      mixer.stopAllAction();
      mixer.uncacheRoot(root);
    }
    clips.push({ name: clip.name, duration: clip.duration, tracks, play: played });
  }
  process.stdout.write(JSON.stringify({ clips }) + '\n');
}

main().catch((err) => {
  console.error(String(err && err.stack ? err.stack : err));
  process.exit(1);
});
