# Params of the workbench's fusion chain on KITTI object frames (a Velodyne HDL-64E 1.73 m
# above the road, image_2 of the KITTI calib), in the deployed layout of
# shared/reference/ai4di/launch_params.yaml: only the nodes and keys changed from the deployed
# defaults. The cloud is first cropped to image_2's view (workbench.pipeline.crop_to_camera).
# pcl_preprocessing_node: crop box x 0..50 m, y -25..25 m, z -2.5..1.0 m (the road and up to
# 2.7 m above it), detectFloor on (the road plane), voxel 0.1 m (the beams are 0.4 deg apart,
# ~0.15 m at 20 m), mapCrop and enableAgg off (one frame, no costmap, no robot pose).
# clustering_node: tolerance 0.5 m (a car's points are sparser than 0.2 m beyond 15 m),
# 10..20000 points (a pedestrian at 30 m is a few dozen voxels), OBB with 10 deg steps.
# detection_matcher_node: the deployed tresh 0.2 (label transfer on KITTI 000000-000002 is
# 2 of 2 from tresh 0 to 0.4, see notebooks/06_projection_matching.ipynb).
kitti:
  pcl_preprocessing_node:
    ros__parameters:
      crop: true
      filter_x_min: 0.0
      filter_x_max: 50.0
      filter_y_min: -25.0
      filter_y_max: 25.0
      filter_z_min: -2.5
      filter_z_max: 1.0
      detectFloor: true
      downSample: true
      voxel_grid_x_res: 0.1
      voxel_grid_y_res: 0.1
      voxel_grid_z_res: 0.1
      mapCrop: false
      enableAgg: false
  clustering_node:
    ros__parameters:
      cluster_tolerance: 0.5
      min_cluster_size: 10
      max_cluster_size: 20000
      OBB: true
      step: 10
  detection_matcher_node:
    ros__parameters:
      tresh: 0.2
      only_match: false
