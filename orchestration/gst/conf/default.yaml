# The README's main job on the embedded default: the low-data regime of §3.5.3 (30% of the gold
# dialogs, silver of size 5N), three iterations, the tiny sim-pretrained CLIP. Under 30 min on 2 cores.
data: {train: 400, val: 60, test: 60, pool: 700, ood: 320, shard_size: 40}
clip_pretrain: true
dialog: {d_model: 128, n_heads: 4, enc_layers: 2, dec_layers: 2, epochs: 8, batch_size: 64, threads: 2,
         length_buckets: 50}  # batches of similar history length: 1.5x faster steps
student_epochs: 2  # passes over gold + silver (silver is 5x gold per iteration and accumulates)
iterations: 3
gold_fraction: 0.3
silver_per_gold: 5.0
rounds: 10
shard_size: 30
