# A dataset root in the YCB-Video layout (the real dataset or your own data).
# symlit.train data=ycb data.root=/path/to/YCB_Video_Dataset data.symmetries=/path/to/symmetries.txt
defaults:
  - base
root: ???
classes: ${.root}/classes.txt
symmetries: ${.root}/symmetries.txt
models_root: ${.root}/models
meshes_root: ${.root}/meshes   # classes without one there register by their shape alone
train_list: image_sets/train.txt
val_list: image_sets/val.txt
test_list: image_sets/test.txt
