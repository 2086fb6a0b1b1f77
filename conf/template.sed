# conf/template.sed - the installed template /etc/fkfd/fkfd.conf, made from
# conf/fkfd.conf by the Makefile (build/fkfd.conf.template): the same
# every-key file with `template = true;`, which fkfd refuses to run, and a
# header saying so in place of fkfd.conf's first paragraph (up to its first
# "#" line).
1i\
# /etc/fkfd/fkfd.conf - fkfd's configuration, as installed: a TEMPLATE.\
# fkfd refuses to run with it until you describe your plant (states,\
# links, sensors: README, "Running in production"; man 5 fkfd.conf) and\
# delete the line `template = true;` below.  The plant in it is made up:\
# it sets every key, each with its default and range, as an example to\
# edit.  Check your edits with: fkfd -c /etc/fkfd/fkfd.conf --check\
# Then: systemctl enable --now fkfd\

1,/^#$/d
s/^template = false;$/template = true;/
