"""Dataset exporters: YOLO, COCO, KITTI, Objectron."""
