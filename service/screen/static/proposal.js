// The object the robot proposes after one touch (service/core/touch_teaching.py): its mask tinted and
// outlined under the proposed box's edges (screen.js draws those). bridge.py's proposal_mask gives the
// outline in 0..1 image coordinates (overlay.proposal_mask).
"use strict";
window.drawProposal = (ctx, ov, W, H, lw) => {
  const mask = ov.proposal_mask || [];
  if (mask.length < 3) return;
  ctx.beginPath();
  mask.forEach(([u, v], i) => (i ? ctx.lineTo(u * W, v * H) : ctx.moveTo(u * W, v * H)));
  ctx.closePath();
  ctx.fillStyle = "rgba(255, 70, 40, 0.3)"; ctx.fill();
  ctx.strokeStyle = "rgba(255, 70, 40, 0.9)"; ctx.lineWidth = lw; ctx.stroke();
};
