// A cyber player exported by `cyberplayer export MODEL --format onnx --dtype float32`,
// run in the browser by ONNX Runtime Web (docs/browser.md). ES module, no bundler.

import * as ort from "./node_modules/onnxruntime-web/dist/ort.wasm.min.mjs";

export { ort };

// ---------------------------------------------------------------- the file's metadata

function readVarint(bytes, pos) {
  let value = 0;
  let shift = 1;
  for (;;) {
    if (pos >= bytes.length) throw new Error("truncated ONNX file");
    const b = bytes[pos++];
    value += (b & 0x7f) * shift; // exact up to 2^53, enough for any length here
    if (b < 0x80) return [value, pos];
    shift *= 128;
  }
}

// The (field number, bytes) of the length-delimited fields of one protobuf message.
function lengthFields(bytes, start, end) {
  const out = [];
  let pos = start;
  while (pos < end) {
    let key;
    [key, pos] = readVarint(bytes, pos);
    const field = Math.floor(key / 8);
    const wire = key % 8;
    if (wire === 0) [, pos] = readVarint(bytes, pos);
    else if (wire === 1) pos += 8;
    else if (wire === 5) pos += 4;
    else if (wire === 2) {
      let len;
      [len, pos] = readVarint(bytes, pos);
      out.push([field, bytes.subarray(pos, pos + len)]);
      pos += len;
    } else throw new Error(`not an ONNX file (protobuf wire type ${wire})`);
  }
  if (pos !== end) throw new Error("truncated ONNX file");
  return out;
}

// ModelProto.metadata_props (field 14) of an ONNX file, as cyberplayer.learn.export
// .read_metadata gives them: values that are JSON text (lists, numbers) parsed.
export function readMetadata(bytes) {
  const text = new TextDecoder();
  const meta = {};
  for (const [field, entry] of lengthFields(bytes, 0, bytes.length)) {
    if (field !== 14) continue;
    let key = "";
    let value = "";
    for (const [f, b] of lengthFields(entry, 0, entry.length)) {
      if (f === 1) key = text.decode(b);
      else if (f === 2) value = text.decode(b);
    }
    try {
      meta[key] = JSON.parse(value);
    } catch {
      meta[key] = value;
    }
  }
  if (!("model_sha256" in meta)) throw new Error("no cyberplayer metadata in this ONNX file");
  return meta;
}

// ------------------------------------------------------------------- the cyber player

async function fetchBytes(url) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`${url}: HTTP ${response.status}`);
  return new Uint8Array(await response.arrayBuffer());
}

// Load an exported CP. Refuses a float64 export: ONNX Runtime Web's WebGPU backend has
// no double-precision kernels, and the page feeds Float32Array observations.
export async function loadCP(url, executionProviders = ["wasm"]) {
  const bytes = await fetchBytes(url);
  const meta = readMetadata(bytes);
  if (meta.dtype !== "float32") {
    throw new Error(
      `${url} is a ${meta.dtype} export; the browser needs float32: ` +
        "cyberplayer export MODEL --format onnx --dtype float32 --out cp.onnx",
    );
  }
  ort.env.wasm.numThreads = 1; // threads need a cross-origin-isolated page
  const session = await ort.InferenceSession.create(bytes, { executionProviders });
  const obsSize = 4 * meta.max_neighbours + meta.signature_inputs;
  return { session, meta, obsSize, actions: Float64Array.from(meta.actions) };
}

// Q-values of `batch` observations (a Float32Array of batch * obsSize raw values, the
// layout of cyberplayer.policy): a Float32Array of batch * actions.length.
export async function qValues(cp, obs, batch) {
  if (obs.length !== batch * cp.obsSize) {
    throw new Error(`expected ${batch} x ${cp.obsSize} observation values, got ${obs.length}`);
  }
  const input = new ort.Tensor("float32", obs, [batch, cp.obsSize]);
  const result = await cp.session.run({ [cp.meta.input]: input });
  return result[cp.meta.output].data;
}

// Greedy action index of each row: argmax of the Q-values, ties to the lowest index.
export function greedy(q, nActions) {
  const batch = q.length / nActions;
  const out = new Int32Array(batch);
  for (let b = 0; b < batch; b++) {
    let best = 0;
    for (let a = 1; a < nActions; a++) {
      if (q[b * nActions + a] > q[b * nActions + best]) best = a;
    }
    out[b] = best;
  }
  return out;
}

// Greedy action indices and their accelerations (units/s^2, the file's `actions`).
export async function act(cp, obs, batch) {
  const index = greedy(await qValues(cp, obs, batch), cp.actions.length);
  return { index, acceleration: Float64Array.from(index, (i) => cp.actions[i]) };
}

// One CP's observation (cyberplayer.policy layout): own position x (units) and velocity
// v (units/s), its real neighbours' positions ys and velocities vys (at most N of them;
// the other slots are ghosts holding the CP's own state), then the signature input.
export function buildObservation(cp, x, v, ys, vys, sigma = null) {
  const n = cp.meta.max_neighbours;
  if (ys.length > n || vys.length !== ys.length) {
    throw new Error(`at most ${n} neighbours, as many velocities as positions`);
  }
  const obs = new Float32Array(cp.obsSize);
  for (let k = 0; k < n; k++) {
    const y = k < ys.length ? ys[k] : x;
    const vy = k < ys.length ? vys[k] : v;
    obs[2 * k] = y;
    obs[2 * k + 1] = vy;
    obs[2 * n + 2 * k] = x - y;
    obs[2 * n + 2 * k + 1] = v - vy;
  }
  if (cp.meta.signature_inputs) {
    if (sigma === null) throw new Error("this CP needs its signature input");
    obs[4 * n] = sigma;
  }
  return obs;
}

// ------------------------------------------------------------- the signature input

// The precomputed draws of `cyberplayer export ... --signature-samples FILE`.
export async function loadSignatureSamples(url) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`${url}: HTTP ${response.status}`);
  const samples = await response.json();
  if (samples.format !== "cyberplayer-signature-samples" || samples.version !== 1) {
    throw new Error(`${url}: not a cyberplayer signature-samples file (version 1)`);
  }
  return samples;
}

// The CP's signature input of one trial: draw `trial` of the samples seen `lead` samples
// ahead, the last sample held (cyberplayer.game.engine.signature_ahead). A new game takes
// another draw, chosen by `random` (default Math.random) unless `trial` is given.
export class SignatureInput {
  constructor(samples, lead, trial = null, random = Math.random) {
    const k = samples.velocity.length;
    this.trial = trial === null ? Math.floor(random() * k) : trial;
    if (!(this.trial >= 0 && this.trial < k)) throw new Error(`no draw ${trial} (${k} draws)`);
    this.velocity = samples.velocity[this.trial];
    this.lead = lead;
  }

  get length() {
    return this.velocity.length;
  }

  // The input at step k (time 0.03 k s), units/s.
  at(k) {
    return this.velocity[Math.min(k + this.lead, this.velocity.length - 1)];
  }
}
