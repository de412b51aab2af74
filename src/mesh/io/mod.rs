//! Mesh readers and writers (PLY, OBJ, OFF, STL), chosen by file extension.
