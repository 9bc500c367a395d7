// The box the robot proposes after one touch (service/core/touch_teaching.py): the object's mask tinted,
// its outline and the box's edges, over the live image. The overlay comes from bridge.py's
// proposal_overlay: edges and the mask's outline in 0..1 image coordinates.
"use strict";
window.drawProposal = (ctx, ov, W, H, lw) => {
  const mask = ov.proposal_mask || [], edges = ov.proposal_edges || [];
  if (mask.length > 2) {
    ctx.beginPath();
    mask.forEach(([u, v], i) => (i ? ctx.lineTo(u * W, v * H) : ctx.moveTo(u * W, v * H)));
    ctx.closePath();
    ctx.fillStyle = "rgba(255, 70, 40, 0.35)"; ctx.fill();
    ctx.strokeStyle = "#ff4628"; ctx.lineWidth = lw; ctx.stroke();
  }
  if (edges.length) {
    ctx.strokeStyle = "#000"; ctx.lineWidth = lw * 3.2;          // a dark halo, then the edges
    for (const pass of [0, 1]) {
      for (const e of edges) {
        ctx.beginPath();
        e.forEach(([u, v], i) => (i ? ctx.lineTo(u * W, v * H) : ctx.moveTo(u * W, v * H)));
        ctx.stroke();
      }
      ctx.strokeStyle = "#3dffa0"; ctx.lineWidth = lw * 1.6;
    }
  }
};
