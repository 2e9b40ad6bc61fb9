// The API client: the clinic's key lives in sessionStorage only (gone when
// the tab closes), and every error is the server's problem body.

const KEY = "podokin.apiKey";

export function getKey() {
  return sessionStorage.getItem(KEY);
}

export function setKey(key) {
  sessionStorage.setItem(KEY, key);
}

export function clearKey() {
  sessionStorage.removeItem(KEY);
}

/** An API answer that was not 2xx; `problem` is the RFC 9457 body. */
export class ApiError extends Error {
  constructor(status, problem) {
    super(problem?.detail || `HTTP ${status}`);
    this.status = status;
    this.problem = problem || {};
  }
}

/**
 * Call the API. `json` sends a JSON body, `form` a FormData; `as` is
 * "json" (default), "binary" (ArrayBuffer), "text" or "none".
 */
export async function api(path, { method = "GET", json, form, as = "json", key = getKey(), signal, headers: extra = {} } = {}) {
  const headers = { ...extra };
  if (key) headers.Authorization = `Bearer ${key}`;
  let body;
  if (json !== undefined) {
    headers["Content-Type"] = "application/json";
    body = JSON.stringify(json);
  } else if (form) {
    body = form;
  }
  let resp;
  try {
    resp = await fetch(path, { method, headers, body, signal });
  } catch (e) {
    if (e.name === "AbortError") throw e;
    throw new ApiError(0, { detail: "The server could not be reached. Check the connection and retry.", code: "network" });
  }
  if (!resp.ok) {
    let problem = null;
    try {
      problem = await resp.json();
    } catch {
      problem = { detail: `The server answered ${resp.status} ${resp.statusText}.` };
    }
    if (resp.status === 401 && key) {
      clearKey();
      window.dispatchEvent(new CustomEvent("podokin:signed-out"));
    }
    throw new ApiError(resp.status, problem);
  }
  if (as === "none" || resp.status === 204) return null;
  if (as === "binary") return resp.arrayBuffer();
  if (as === "text") return resp.text();
  return resp.json();
}

/** Decode GET /v1/trials/{id}/pressure?format=binary. */
export function decodePressureBinary(buf) {
  const dv = new DataView(buf);
  if (buf.byteLength < 20) throw new Error("pressure stream too short");
  const rows = dv.getUint32(0, true), cols = dv.getUint32(4, true), frames = dv.getUint32(8, true);
  const rowPitch = dv.getFloat32(12, true), colPitch = dv.getFloat32(16, true);
  const need = 20 + 4 * frames + 4 * frames * rows * cols;
  if (buf.byteLength < need) throw new Error("pressure stream truncated");
  const times = new Float32Array(buf.slice(20, 20 + 4 * frames));
  const values = new Float32Array(buf.slice(20 + 4 * frames, need));
  return { rows, cols, frames, rowPitch, colPitch, times, values };
}
