spacing: yes
