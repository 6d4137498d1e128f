graspbench experiment planners --planners random,mlgsl,ggcnn2 --workers 2
