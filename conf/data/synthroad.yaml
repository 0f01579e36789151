_target_: safemap_geo.data.SynthRoadDataModule
train_size: 2000
val_size: 100
test_size: 100
batch_size: 8
num_workers: 1
seed: ${seed}
image_size: [128, 352]
rig: ${rig}
cache_dir: ${paths.cache_dir}
# bound on the sample cache (uint8 images, least recently used removed first; the defaults take about 1.8 GB)
cache_max_gb: 4.0
# previous key frames per item ({frames: 1, dt: 0.5, speed: [4.0, 14.0]}, data/synthroad/sequence.py); null: single frames
sequence: null
