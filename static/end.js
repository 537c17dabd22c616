"use strict";
(async () => {
  const end = document.getElementById("end");
  await Outbox.drained();
  document.getElementById("saving").hidden = true;
  document.getElementById("done").hidden = false;
  const target = end.dataset.redirect;
  if (target) setTimeout(() => window.location.assign(target), 1500);
})();
