output: {export: [npz, fbx]}
