"use strict";
// A page for someone who does not take part (declined, screened out): on to the
// recruitment platform's address after a moment to read it.
(() => {
  const target = document.getElementById("send-on").dataset.redirect;
  if (target) setTimeout(() => window.location.assign(target), 1500);
})();
