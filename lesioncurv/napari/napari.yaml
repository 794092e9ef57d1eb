name: lesioncurv
display_name: lesioncurv
visibility: public
categories: ["IO", "Measurement", "Visualization"]
contributions:
  commands:
    - id: lesioncurv.get_reader
      python_name: lesioncurv.napari._reader:get_reader
      title: Open a mask (Labels) or its image (Image) in world LPS mm
    - id: lesioncurv.write_surface
      python_name: lesioncurv.napari._writer:write_surface
      title: Save a Surface layer with its per-vertex values
    - id: lesioncurv.lesion_curvature
      python_name: lesioncurv.napari._widget:LesionCurvatureWidget
      title: Lesion curvature
  readers:
    - command: lesioncurv.get_reader
      filename_patterns: ["*.nii", "*.nii.gz", "*.nrrd", "*.nhdr", "*.mha", "*.mhd"]
      accepts_directories: true
  writers:
    - command: lesioncurv.write_surface
      layer_types: ["surface"]
      filename_extensions: [".vtk", ".vtp"]
      display_name: VTK mesh with per-vertex values
  widgets:
    - command: lesioncurv.lesion_curvature
      display_name: Lesion curvature
