"""Every read and write of files: URDF, OBJ/MTL, dataset folders, work-folder artefacts."""
