// Sign-in: the token comes from `/?token=...` (then removed from the address bar) or from
// sessionStorage, else from the sign-in form. It is checked with GET /api/health; the role
// itself arrives in the websocket's hello.

const KEY = "lumenforce.token";

/** The token in the URL's ?token= (removed from the address bar), or null. */
export function takeTokenFromUrl() {
  const url = new URL(window.location.href);
  const token = url.searchParams.get("token");
  if (token === null) return null;
  url.searchParams.delete("token");
  const rest = url.searchParams.toString();
  window.history.replaceState(window.history.state, "", url.pathname + (rest ? `?${rest}` : "") + url.hash);
  return token.trim() || null;
}

export function storedToken() {
  try { return sessionStorage.getItem(KEY); } catch { return null; }
}

export function storeToken(token) {
  try { sessionStorage.setItem(KEY, token); } catch { /* private mode: kept in memory only */ }
}

export function forgetToken() {
  try { sessionStorage.removeItem(KEY); } catch { /* nothing stored */ }
}

/** "ok" when the service accepts the token, "unauthorized" (401), or "unreachable". */
export async function checkToken(token) {
  try {
    const r = await fetch("/api/health", { headers: { Authorization: `Bearer ${token}` }, cache: "no-store" });
    if (r.status === 401) return "unauthorized";
    return r.ok || r.status === 403 ? "ok" : "unreachable";
  } catch {
    return "unreachable";
  }
}

/** Show the sign-in form; resolves with a token the service accepted. */
export function askForToken(message = "") {
  const section = document.getElementById("signin");
  const form = document.getElementById("signin-form");
  const input = document.getElementById("signin-token");
  const error = document.getElementById("signin-error");
  const submit = document.getElementById("signin-submit");
  document.getElementById("app").hidden = true;
  section.hidden = false;
  error.hidden = !message;
  error.textContent = message;
  input.value = "";
  input.focus();
  return new Promise((resolve) => {
    const onSubmit = async (event) => {
      event.preventDefault();
      const token = input.value.trim();
      if (!token) return;
      submit.disabled = true;
      const verdict = await checkToken(token);
      submit.disabled = false;
      if (verdict === "unauthorized") {
        error.textContent = "The service does not know this token.";
        error.hidden = false;
        input.select();
        return;
      }
      if (verdict === "unreachable") {
        error.textContent = "The service does not answer; check that lumenforce serve is running.";
        error.hidden = false;
        return;
      }
      form.removeEventListener("submit", onSubmit);
      section.hidden = true;
      resolve(token);
    };
    form.addEventListener("submit", onSubmit);
  });
}
