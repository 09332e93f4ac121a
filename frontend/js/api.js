// REST client: every request carries `Authorization: Bearer <token>`; errors carry the
// service's `detail`. Downloads are fetched with the header and saved through a Blob URL, so
// the token never appears in a URL (nor in the service's access log).

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail || `HTTP ${status}`);
    this.status = status;
    this.detail = detail;
  }
}

async function detailOf(response) {
  try {
    const body = await response.json();
    if (typeof body.detail === "string") return body.detail;
    return JSON.stringify(body.detail ?? body);
  } catch {
    return response.statusText || `HTTP ${response.status}`;
  }
}

export class Api {
  constructor(token, { onUnauthorized } = {}) {
    this.token = token;
    this.onUnauthorized = onUnauthorized || (() => {});
  }

  headers(extra = {}) {
    return { Authorization: `Bearer ${this.token}`, ...extra };
  }

  async request(method, path, body, { timeoutMs = 8000, keepalive = false } = {}) {
    const init = { method, headers: this.headers(), keepalive, cache: "no-store" };
    if (body !== undefined) {
      init.headers["Content-Type"] = "application/json";
      init.body = JSON.stringify(body);
    }
    const response = await this._fetch(method, path, init, timeoutMs);
    if (response.status === 204) return null;
    const type = response.headers.get("content-type") || "";
    return type.includes("json") ? response.json() : response.text();
  }

  /** PUT a body (text, a File or Blob) as `contentType` to path + query; the answer's JSON. */
  async upload(path, body, contentType, query = "", { timeoutMs = 15000 } = {}) {
    const init = { method: "PUT", headers: this.headers({ "Content-Type": contentType }), body, cache: "no-store" };
    return (await this._fetch("PUT", path + query, init, timeoutMs)).json();
  }

  /** POST a FormData (multipart; the browser sets its boundary) to path + query; the JSON. */
  async form(path, formData, query = "", { timeoutMs = 60000 } = {}) {
    const init = { method: "POST", headers: this.headers(), body: formData, cache: "no-store" };
    return (await this._fetch("POST", path + query, init, timeoutMs)).json();
  }

  /** fetch with a timeout; an error status becomes an ApiError with the service's detail. */
  async _fetch(method, path, init, timeoutMs) {
    const controller = new AbortController();
    const timer = setTimeout(() => controller.abort(), timeoutMs);
    let response;
    try {
      response = await fetch(path, { ...init, signal: controller.signal });
    } catch (exc) {
      throw new ApiError(0, exc.name === "AbortError" ? `${method} ${path}: no answer in ${timeoutMs} ms`
        : `${method} ${path}: the service is unreachable`);
    } finally {
      clearTimeout(timer);
    }
    if (!response.ok) {
      const detail = await detailOf(response);
      if (response.status === 401) this.onUnauthorized(detail);
      throw new ApiError(response.status, detail);
    }
    return response;
  }

  get(path, opts) { return this.request("GET", path, undefined, opts); }
  post(path, body, opts) { return this.request("POST", path, body, opts); }

  /** GET `path` with the bearer header as a Blob (an image, a download). */
  async blob(path, { timeoutMs = 60000 } = {}) {
    const init = { method: "GET", headers: this.headers(), cache: "no-store" };
    return (await this._fetch("GET", path, init, timeoutMs)).blob();
  }

  /** Fetch `path` with the bearer header and save it as `filename` (a Blob URL download). */
  async download(path, filename) {
    const blob = await this.blob(path, { timeoutMs: 600_000 });
    const url = URL.createObjectURL(blob);
    const a = document.createElement("a");
    a.href = url;
    a.download = filename;
    a.style.display = "none";
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 60_000);
    return blob.size;
  }
}
