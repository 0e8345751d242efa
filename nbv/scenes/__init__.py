"""The scenes and rendering phase: procedural rooms, meshes and houses as scene folders,
the view sphere and its moves, depth rendering and the render file.
"""
