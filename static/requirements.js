// The welcome page tells the server what the device gives a video: the width the clip
// page's stage would have in this window (an unseen copy of it, #probe) and the primary
// pointer. Where the study sets requirements and the device does not meet them, it says so
// before the participant agrees; the server decides (a screen-out page, with the study's
// code) when they agree anyway.
"use strict";
(() => {
  const form = document.getElementById("consent");
  const probe = document.getElementById("probe");
  if (!form || !probe) return;
  const notice = document.getElementById("device-notice");
  const minPx = Number(form.dataset.minVideoPx || 0);
  const needsFine = form.dataset.finePointer === "yes";
  const pointer = () => (matchMedia("(pointer: fine)").matches ? "fine"
    : matchMedia("(pointer: coarse)").matches ? "coarse" : "none");
  const update = () => {
    const px = Math.floor(probe.getBoundingClientRect().width);
    form.elements.video_px.value = String(px);
    form.elements.pointer.value = pointer();
    const shown = document.getElementById("device-px");
    if (shown) shown.textContent = t("%(px)s pixels", { px });
    if (notice) notice.hidden = !((minPx && px < minPx) || (needsFine && pointer() !== "fine"));
  };
  update();
  window.addEventListener("resize", update);
})();
