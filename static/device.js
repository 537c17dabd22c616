// The demographics form also tells the study what the participant watches on: screen and
// window size (CSS px) and the primary pointer (fine: mouse or pen; coarse: touch).
"use strict";
(() => {
  const set = (name, value) => { const el = document.querySelector(`input[name=${name}]`); if (el) el.value = value; };
  set("screen", `${screen.width}x${screen.height}`);
  set("viewport", `${window.innerWidth}x${window.innerHeight}`);
  const pointer = matchMedia("(pointer: coarse)").matches ? "coarse"
    : matchMedia("(pointer: fine)").matches ? "fine" : "none";
  set("pointer", pointer);
})();
