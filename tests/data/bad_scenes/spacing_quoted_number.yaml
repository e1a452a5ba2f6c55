spacing: "0.02"
