import numpy as np, trimesh, pymeshlab, subprocess
out='/work/main/tests/data/meshes/'
a=trimesh.creation.icosphere(2, 1.0); b=trimesh.creation.icosphere(2, 1.0); b.apply_translation([0.9,0.13,0.07])
m=trimesh.util.concatenate([a,b]); m.export(out+'folded_two_spheres.ply', encoding='ascii')
c=trimesh.creation.icosphere(3, 1.0); V=c.vertices.copy()
for i,s in [(0,-1.4),(17,-0.6),(40,0.2)]: V[i]=V[i]*s
trimesh.Trimesh(V,c.faces,process=False).export(out+'folded_pushed_sphere.ply', encoding='ascii')
for f in ['folded_two_spheres.ply','folded_pushed_sphere.ply']:
    ms=pymeshlab.MeshSet(); ms.load_new_mesh(out+f); ms.compute_selection_by_self_intersections_per_face(); print(f, ms.current_mesh().face_number(), ms.current_mesh().selected_face_number())
