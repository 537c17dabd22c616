"use strict";
// The declined page: on to the recruitment platform's address after a moment to read it.
(() => {
  const target = document.getElementById("declined").dataset.redirect;
  if (target) setTimeout(() => window.location.assign(target), 1500);
})();
