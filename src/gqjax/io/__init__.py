"""Host I/O for the applications: grasp files (:mod:`gqjax.io.grasp_files`)
and pictures (:mod:`gqjax.io.render`).  Nothing here is traced."""
