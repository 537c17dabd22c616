// A durable outbox: every event is kept in localStorage until the server acknowledges it,
// and retried with exponential backoff (1 s doubling to 30 s). Pages that leave (Next, the
// end page's redirect) wait for `Outbox.drained()` first, so nothing is cut off. A 4xx
// (other than 408/429) would be refused again and is dropped; the listeners are told, so
// the page can say "not saved" for its own view (a 409 for an earlier, finished view is
// an answer that is final already and is dropped quietly).
"use strict";
// The page's language: the messages the scripts show, as the server translated them
// (templates/base.html, #messages; app/i18n.py). A message without an entry shows as
// written; %(name)s takes values[name].
const MESSAGES = (() => {
  try { return JSON.parse(document.getElementById("messages").textContent) || {}; } catch (e) { return {}; }
})();
const t = (message, values = {}) =>
  (MESSAGES[message] || message).replace(/%\((\w+)\)s/g, (_, k) => String(values[k]));
const Outbox = (() => {
  const KEY = "legible-outbox";
  const load = () => { try { return JSON.parse(localStorage.getItem(KEY) || "[]"); } catch (e) { return []; } };
  const save = (q) => { try { localStorage.setItem(KEY, JSON.stringify(q)); } catch (e) { /* private mode: memory only */ } };
  let queue = load();
  let sending = false;
  let delay = 1000;
  let waiters = [];
  const listeners = [];
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  // Listeners get (state, events left, the event, its HTTP status) for "sent" and "refused".
  const notify = (state, ev, status) => listeners.forEach((f) => f(state, queue.length, ev, status));

  async function flush() {
    if (sending) return;
    sending = true;
    while (queue.length) {
      const ev = queue[0];
      let status = 0;
      try {
        const r = await fetch(ev.url, {
          method: "POST", credentials: "same-origin",
          headers: { "Content-Type": "application/json" }, body: JSON.stringify(ev.body),
        });
        status = r.status;
      } catch (e) { status = 0; }
      // Delivered (2xx), or refused for good (a 4xx other than timeouts would be refused again).
      if ((status >= 200 && status < 300) || (status >= 400 && status < 500 && status !== 408 && status !== 429)) {
        queue = load().filter((q) => q.id !== ev.id);
        save(queue);
        delay = 1000;
        notify(status < 300 ? "sent" : "refused", ev, status);
        continue;
      }
      notify("retrying");
      await sleep(delay);
      delay = Math.min(delay * 2, 30000);
      queue = load();
    }
    sending = false;
    notify("idle");
    const w = waiters; waiters = []; w.forEach((f) => f());
  }

  function push(url, body) {
    queue = load();
    queue.push({ id: body.uuid || String(Date.now()) + Math.random(), url, body });
    save(queue);
    flush();
  }

  function drained() {
    queue = load();
    if (!queue.length && !sending) return Promise.resolve();
    return new Promise((resolve) => { waiters.push(resolve); flush(); });
  }

  window.addEventListener("online", flush);
  setTimeout(flush, 0);
  return { push, drained, size: () => load().length, onChange: (f) => listeners.push(f) };
})();
